"""Dong-Si & Mourikis closed-form initialization (the OpenVINS default) and its VI-BA.

Linear system over every feature position p_f (in I0), v_I0 and g_I0 (paper Eq.
linear_state_vector_feature / linear_feature): for the observation of track f in keyframe i
at normalized (u, v), with H = [[1, 0, -u], [0, 1, -v]] R_C_I R_Ii_I0,

    H p_f - Δt_i H v_I0 + ½ Δt_i² H g_I0 = H (alpha_i + R_I0_Ii p_I_C).

Each feature's 3x3 block is eliminated (Schur complement) to a 6x6 system in [v, g], solved
with |g| = 9.81 by the linear stage's constrained solver; the features are recovered after.
Scale is metric by construction (1). The VI-BA then optimizes IMU states and landmarks.
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np

from ffinit_core.features.klt import Tracks
from ffinit_core.init import checks, viba
from ffinit_core.init.landmarks import (
    camera_pose_factors,
    normalized,
    reprojection_summary,
    solve_rejecting_tracks,
    triangulate,
    warm_start,
)
from ffinit_core.init.linear import linear_solution, solve_constrained_batch
from ffinit_core.init.records import (
    Failure,
    LinearSolution,
    Preintegration,
    RefinedSolution,
    Window,
)
from ffinit_core.options import InitConfig
from ffinit_core.types import Calibration

#: A feature whose 3x3 block has eigenvalue ratio below this cannot be eliminated.
MIN_FEATURE_RATIO = 1e-10


def parallax_deg(tracks: Tracks, preint: Preintegration, calib: Calibration, camera: Any):
    """Per track: angle between its bearing in keyframe 0 and its rotation-compensated
    bearing in its last keyframe (pure rotation gives 0)."""
    uv = normalized(tracks.pixels, camera)
    last = tracks.num_frames - 1 - np.argmax(tracks.valid[:, ::-1], axis=1)
    b0 = np.c_[uv[:, 0], np.ones(tracks.num_tracks)]
    bi = np.c_[uv[np.arange(tracks.num_tracks), last], np.ones(tracks.num_tracks)]
    R_C0_Ci = calib.R_I_C.T @ preint.R_I0_Ii[last] @ calib.R_I_C  # [T,3,3]
    bi = np.einsum("tij,tj->ti", R_C0_Ci, bi)
    c = np.sum(b0 * bi, 1) / (np.linalg.norm(b0, axis=1) * np.linalg.norm(bi, axis=1))
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def solve_dongsi(
    window: Window,
    preint: Preintegration,
    tracks: Tracks,
    config: InitConfig,
    calib: Calibration,
    camera: Any,
) -> tuple[LinearSolution, dict] | Failure:
    """Closed-form v_I0, g_I0 (and landmarks in I0) from KLT tracks and the preintegration."""
    n_tr = tracks.num_tracks
    min_tracks = config.accept.min_tracks
    fail = checks.gate(
        "obs.too_few_tracks", n_tr, min_tracks, lambda: f"{n_tr} tracks < {min_tracks}"
    )
    if fail is not None:
        return fail
    par = float(np.median(parallax_deg(tracks, preint, calib, camera)))
    fail = checks.gate(
        "obs.low_parallax", par, config.accept.min_parallax_deg,
        lambda: f"median feature parallax {par:.2f}° < {config.accept.min_parallax_deg}°",
    )  # fmt: skip
    if fail is not None:
        return fail
    uv = normalized(tracks.pixels, camera)
    R_C_I = calib.R_I_C.T
    Nff = np.zeros((n_tr, 3, 3))
    Nfx = np.zeros((n_tr, 3, 6))
    rf = np.zeros((n_tr, 3))
    Nxx = np.zeros((6, 6))
    rx = np.zeros(6)
    rows = []
    for i in range(tracks.num_frames):
        v = tracks.valid[:, i]
        if not np.any(v):
            continue
        P = np.zeros((int(v.sum()), 2, 3))
        P[:, 0, 0] = P[:, 1, 1] = 1.0
        P[:, 0, 2], P[:, 1, 2] = -uv[v, i, 0], -uv[v, i, 1]
        H = P @ (R_C_I @ preint.R_I0_Ii[i].T)
        dt = preint.dt_s[i]
        Ax = np.concatenate([-dt * H, 0.5 * dt**2 * H], axis=2)  # [m,2,6]
        b = H @ (preint.alpha_I0[i] + preint.R_I0_Ii[i] @ calib.p_I_C)  # [m,2]
        Ht = np.swapaxes(H, 1, 2)
        Nff[v] += Ht @ H
        Nfx[v] += Ht @ Ax
        rf[v] += np.einsum("mji,mj->mi", H, b)
        Nxx += np.einsum("mji,mjk->ik", Ax, Ax)
        rx += np.einsum("mji,mj->i", Ax, b)
        rows.append((np.flatnonzero(v), H, Ax, b))
    ev = np.linalg.eigvalsh(Nff)
    ok = ev[:, 0] > MIN_FEATURE_RATIO * np.maximum(ev[:, 2], 1e-300)
    fail = checks.gate(
        "obs.too_few_tracks", int(ok.sum()), min_tracks,
        lambda: f"{int(ok.sum())} tracks with a triangulable feature < {min_tracks}",
        note="triangulable",
    )  # fmt: skip
    if fail is not None:
        return fail
    # Unusable features are removed from the [v, g] system with their own rows.
    for idx, _, Ax, b in rows:
        bad = ~ok[idx]
        if np.any(bad):
            Nxx -= np.einsum("mji,mjk->ik", Ax[bad], Ax[bad])
            rx -= np.einsum("mji,mj->i", Ax[bad], b[bad])
    Nff_inv = np.linalg.inv(Nff[ok])
    G = Nff_inv @ Nfx[ok]  # [T,3,6]
    N6 = Nxx - np.einsum("tji,tjk->ik", Nfx[ok], G)
    r6 = rx - np.einsum("tji,tj->i", G, rf[ok])
    N6 = 0.5 * (N6 + N6.T)
    eig = np.linalg.eigvalsh(N6)
    cond = float(np.sqrt(eig[-1] / eig[0])) if eig[0] > 0 else float("inf")
    max_cond = config.accept.max_cond_block
    fail = checks.gate(
        "lin.ill_conditioned", cond, max_cond,
        lambda: f"condition number {cond:.3g} of the [v, g] system > {max_cond:.3g}",
        note="[v, g] system",
    )  # fmt: skip
    if fail is not None:
        return fail
    # The linear stage's constrained solver works on [s, v, g]: give it a decoupled dummy s.
    N7 = np.eye(7)
    N7[1:, 1:] = N6
    x = solve_constrained_batch(N7[None], np.r_[0.0, r6][None], config.gravity)[0]
    if not np.all(np.isfinite(x)):
        return checks.gate(
            "lin.nonfinite", None, None, "the constrained [v, g] solve failed", passed=False
        )
    xg = x[1:]
    p_f = np.full((n_tr, 3), np.nan)
    p_f[ok] = np.einsum("tij,tj->ti", Nff_inv, rf[ok] - Nfx[ok] @ xg)
    res_all = []
    for idx, H, Ax, b in rows:
        m = ok[idx]
        r = np.einsum("mij,mj->mi", H[m], p_f[idx[m]]) + Ax[m] @ xg - b[m]
        res_all.append(np.linalg.norm(r, axis=1))
    res_all = np.concatenate(res_all)
    mean_res = float(np.mean(res_all)) if res_all.size else float("nan")
    linear = linear_solution(np.r_[1.0, xg], preint, mean_res)
    info = {
        "landmarks_I0": p_f,
        "track_mask": ok,
        "num_tracks": int(ok.sum()),
        "parallax_deg": par,
        "cond": cond,
        # of the [v, g] system with the features eliminated (sqrt of its normal matrix's
        # eigenvalues, largest first): what the pipeline reports as linear singular values
        "singular_values": np.sqrt(np.clip(eig[::-1], 0.0, None)).tolist(),
        "mean_residual": mean_res,
    }
    return linear, info


def refine_dongsi(
    window: Window,
    preint: Preintegration,
    tracks: Tracks,
    linear: LinearSolution,
    config: InitConfig,
    calib: Calibration,
    camera: Any,
    on_iteration: viba.IterationHook | None = None,
) -> RefinedSolution | Failure:
    """VI-BA over the keyframe states and the landmarks of the tracks (scale 1: metric);
    on_iteration: the solver's cost per iteration (viba.solve_lm)."""
    L, ratio = triangulate(tracks.pixels, tracks.valid, linear.R_G_Ii, linear.p_G_Ii, calib, camera)
    keep = np.all(np.isfinite(L), axis=1) & (ratio > MIN_FEATURE_RATIO)
    fail = checks.gate(
        "obs.too_few_tracks", int(keep.sum()), config.accept.min_tracks,
        lambda: f"{int(keep.sum())} triangulable tracks < {config.accept.min_tracks}",
        note="triangulated from the linear poses",
    )  # fmt: skip
    if fail is not None:
        return fail
    pixels, valid, L = tracks.pixels[keep], tracks.valid[keep], L[keep]

    def build(sel: np.ndarray, previous: gtsam.Values | None):
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        n_kf = viba.add_inertial(graph, values, preint, linear, config, calib)
        for t, t_old in enumerate(np.flatnonzero(sel)):
            start = L[t_old] if previous is None else previous.atPoint3(viba.L(int(t_old)))
            values.insert(viba.L(t), start)
        if previous is not None:
            warm_start(values, previous, n_kf)
        for f in camera_pose_factors(pixels[sel], valid[sel], calib, camera, config):
            graph.add(f)
        return graph, values, n_kf

    try:
        outcome, graph, n_kf, sel = solve_rejecting_tracks(
            build, pixels, valid, calib, camera, config, on_iteration
        )
    except RuntimeError as exc:
        return Failure("nl", "nl.solver", f"Levenberg-Marquardt failed: {exc}")
    mean_px, per_frame, _ = reprojection_summary(
        outcome.values, pixels[sel], valid[sel], calib, camera
    )
    return viba.refined_solution(
        "dongsi", outcome, n_kf, np.array([1.0]), mean_px, graph, config.gravity, per_frame
    )
