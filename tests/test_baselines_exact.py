"""LC, Dep.(AB) and Dep.(Const.) on constructed truth (test_refine_problem's room, motion and
noise-free IMU): exact observations of ray-cast features, their exact depth, the exact
camera poses. Each method must then give gravity < 0.01 deg, velocity < 0.002 m/s and scale
< 0.1 % (issue 13); Dep.(AB) recovers an injected depth affine, LC an injected gyroscope bias,
and degenerate inputs are refused with a category instead of raising.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from test_refine_ff import angle_deg
from test_refine_problem import Problem, make_problem, raycast

from ffinit_core.baselines.dep_ab import affine_landmarks, solve_dep_ab
from ffinit_core.baselines.dongsi import dongsi_linear, in_front
from ffinit_core.baselines.feature_ba import (
    DepthFactors,
    depth_start,
    landmark_depths,
    refine_features,
)
from ffinit_core.baselines.lc import align, aligned_states, gyro_bias
from ffinit_core.init.landmarks import triangulate_normalized
from ffinit_core.init.records import Failure
from ffinit_core.options import InitConfig

CFG = InitConfig()


@dataclass
class Observed:
    """uv [T,N,2] exact normalized observations (NaN: not seen), z [T,N] their metric depth
    in each camera, the camera poses R_C0_Ci [N,3,3], p_C0_Ci [N,3] (metric)."""

    uv: np.ndarray
    z: np.ndarray
    R_C0_Ci: np.ndarray
    p_C0_Ci: np.ndarray


def observe(prob: Problem, anchors=(0, 1, 2, 3), per_anchor: int = 49, seed: int = 5) -> Observed:
    """Features born at each anchor keyframe (jittered grid pixels ray-cast into the room),
    seen in every keyframe whose image they fall in (the room is convex: no occlusion)."""
    rng = np.random.default_rng(seed)
    cam = prob.camera
    n = prob.R_G_Ii.shape[0]
    side = int(np.ceil(np.sqrt(per_anchor)))
    L = []
    for j in anchors:
        if j >= n:
            continue
        gu, gv = np.meshgrid(np.arange(side), np.arange(side))
        u = (gu.ravel()[:per_anchor] + rng.uniform(0.2, 0.8, per_anchor)) * cam.width / side
        v = (gv.ravel()[:per_anchor] + rng.uniform(0.2, 0.8, per_anchor)) * cam.height / side
        R, p = prob.T_G_C(j)
        d = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u)], 1) @ R.T
        o = p + prob.extra["p_w0"]
        L.append(o + raycast(o, d)[:, None] * d - prob.extra["p_w0"])
    L = np.concatenate(L)
    uv = np.full((len(L), n, 2), np.nan)
    z = np.full((len(L), n), np.nan)
    for i in range(n):
        R, p = prob.T_G_C(i)
        P = (L - p) @ R
        q = P[:, :2] / P[:, 2:]
        px = q * [cam.fx, cam.fy] + [cam.cx, cam.cy]
        ok = (P[:, 2] > 0.1) & (px[:, 0] >= 0) & (px[:, 0] < cam.width)
        ok &= (px[:, 1] >= 0) & (px[:, 1] < cam.height)
        uv[ok, i], z[ok, i] = q[ok], P[ok, 2]
    R0, p0 = prob.T_G_C(0)
    R_C0 = np.stack([R0.T @ prob.T_G_C(i)[0] for i in range(n)])
    p_C0 = np.stack([R0.T @ (prob.T_G_C(i)[1] - p0) for i in range(n)])
    return Observed(uv, z, R_C0, p_C0)


def scale_px(uv: np.ndarray, prob: Problem) -> np.ndarray:
    return np.full(uv.shape[:2], prob.camera.fx)


def lc_linear(prob: Problem, obs: Observed):
    R, p = obs.R_C0_Ci, obs.p_C0_Ci / prob.true_scale  # predicted scale
    b_g, pre, res = gyro_bias(R, prob.preint, prob.imu, prob.window.t_ns, prob.calib, 9.81)
    return b_g, pre, align(R, p, pre, prob.calib, CFG), res


# ------------------------------------------------------------------------------------ LC
def test_lc_alignment_is_exact_at_one_second():
    prob = make_problem(seed=0, window_s=1.0)
    obs = observe(prob)
    b_g, pre, al, res = lc_linear(prob, obs)
    assert not isinstance(al, Failure), al
    assert np.linalg.norm(b_g) < 1e-4 and res < 1e-5  # bias-free IMU, exact rotations
    assert angle_deg(al.g_I0, prob.g_I0) < 0.01
    assert np.linalg.norm(al.v_k[0] - prob.v_I0) < 0.002
    assert abs(al.scale / prob.true_scale - 1) < 1e-3
    # the feature VI-BA from the aligned trajectory keeps it exact
    R, p = obs.R_C0_Ci, obs.p_C0_Ci / prob.true_scale
    linear, traj = aligned_states(al, R, p, prob.calib, b_g, res)
    assert (
        np.abs(traj.p_G_Ci[0] - linear.p_G_Ii[0] - linear.R_G_Ii[0] @ prob.calib.p_I_C).max()
        < 1e-12
    )
    L_G, _ = triangulate_normalized(obs.uv, np.isfinite(obs.uv[..., 0]), linear.R_G_Ii,
                                    linear.p_G_Ii, prob.calib)  # fmt: skip
    ba = refine_features("lc", obs.uv, pre, linear, L_G, prob.calib, CFG, scale_px(obs.uv, prob))
    assert not isinstance(ba, Failure), ba
    assert ba.refined.metric and ba.refined.converged
    assert angle_deg(ba.refined.g_I0, prob.g_I0) < 0.01
    assert np.linalg.norm(ba.refined.v_I0 - prob.v_I0) < 0.002


def test_lc_gyro_bias_step_recovers_an_injected_constant_bias():
    b_true = np.array([0.012, -0.021, 0.017])
    prob = make_problem(seed=2, window_s=1.0, bias_g=b_true)  # preintegrated at zero bias
    b_g, _, al, _ = lc_linear(prob, observe(prob))
    assert np.linalg.norm(b_g - b_true) < 0.05 * np.linalg.norm(b_true)
    assert not isinstance(al, Failure) and angle_deg(al.g_I0, prob.g_I0) < 0.01


def test_lc_with_two_keyframes_is_rank_deficient():
    prob = make_problem(seed=0, window_s=1.0, n_kf=2)
    *_, al, _ = lc_linear(prob, observe(prob))
    assert isinstance(al, Failure) and al.reason == "lin.rank_deficient"
    assert al.category == "lin" and al.measured < al.threshold


def test_lc_without_rotation_is_refused_by_the_excitation_gate():
    # With a constant orientation the relative rotations are the identity: the gyroscope
    # bias step still reads the integrated gyro (it stays well posed), so the categorized
    # refusal of such a window is the excitation gate every method passes first.
    from ffinit_core.init.window import select_window

    class Frames:
        t_ns = 1_000_000_000 + 50_000_000 * np.arange(40, dtype=np.int64)

        def __len__(self):
            return 40

        def nearest(self, t):
            return int(np.argmin(np.abs(self.t_ns - t)))

    from ffinit_core.types import ImuData

    t_imu = 1_000_000_000 + 5_000_000 * np.arange(420, dtype=np.int64)
    still = ImuData(t_imu, np.zeros((420, 3)), np.tile([0.0, 0.0, 9.81], (420, 1)))

    class Seq:
        frames, imu = Frames(), still

    win = select_window(Seq(), int(Frames.t_ns[-1]), CFG.replace(method="lc"), load_images=False)
    assert isinstance(win, Failure) and win.reason == "obs.low_rotation"
    assert win.measured == pytest.approx(0.0) and win.threshold == 10.0


# ---------------------------------------------------------------------------- Dep.(AB)
def test_dep_ab_is_exact_with_exact_depth():
    prob = make_problem(seed=0)
    obs = observe(prob)
    d = obs.z / prob.true_scale  # the model's depth: metric / true scale
    out = solve_dep_ab(obs.uv, d, prob.preint, prob.calib, CFG)
    assert not isinstance(out, Failure), out
    sol, aff = out
    assert aff.anchors.tolist() == [0, 1, 2, 3]
    assert angle_deg(sol.g_I0, prob.g_I0) < 0.01
    assert np.linalg.norm(sol.v_I0 - prob.v_I0) < 0.002
    assert abs(sol.scale / prob.true_scale - 1) < 1e-3
    assert np.all(np.abs(aff.a / prob.true_scale - 1) < 1e-3) and np.abs(aff.b).max() < 1e-3


def test_dep_ab_recovers_a_per_frame_affine_of_the_depth():
    # metric z = 1.3 d + 0.2 m in every keyframe: the model's depth is d = (z - 0.2) / 1.3
    prob = make_problem(seed=1)
    obs = observe(prob)
    d = (obs.z - 0.2) / 1.3
    sol, aff = solve_dep_ab(obs.uv, d, prob.preint, prob.calib, CFG)
    assert np.all(np.abs(aff.a / 1.3 - 1) < 0.01) and np.all(np.abs(aff.b / 0.2 - 1) < 0.01)
    assert angle_deg(sol.g_I0, prob.g_I0) < 0.01
    # refined with the affine depth factors, from the closed form's landmarks
    L_G = affine_landmarks(aff, sol.v_I0, sol.g_I0, obs.uv, d, prob.preint, prob.calib)
    L_G = L_G @ sol.R_G_I0.T
    z = landmark_depths(L_G, sol.R_G_Ii, sol.p_G_Ii, prob.calib)
    factors = DepthFactors(d, depth_start(z, d, shift=True), shift=True)
    ba = refine_features("dep_ab", obs.uv, prob.preint, sol, L_G, prob.calib, CFG,
                         scale_px(obs.uv, prob), factors, metric=False)  # fmt: skip
    assert not isinstance(ba, Failure), ba
    assert np.all(np.abs(ba.a / 1.3 - 1) < 0.01) and np.all(np.abs(ba.b / 0.2 - 1) < 0.01)
    assert angle_deg(ba.refined.g_I0, prob.g_I0) < 0.01
    assert np.linalg.norm(ba.refined.v_I0 - prob.v_I0) < 0.002


def test_dep_ab_with_two_keyframes_is_rank_deficient():
    prob = make_problem(seed=0, n_kf=2)
    obs = observe(prob)
    out = solve_dep_ab(obs.uv, obs.z / prob.true_scale, prob.preint, prob.calib, CFG)
    assert isinstance(out, Failure) and out.reason == "lin.rank_deficient"


def test_dep_ab_with_three_tracks_has_too_few():
    prob = make_problem(seed=0)
    obs = observe(prob)
    uv, d = obs.uv[:3], obs.z[:3] / prob.true_scale
    out = solve_dep_ab(uv, d, prob.preint, prob.calib, CFG)
    assert isinstance(out, Failure) and out.reason == "obs.too_few_tracks"
    assert out.measured <= 3 and out.threshold == 8


# ------------------------------------------------------------------------ Dep.(Const.)
def test_dep_const_is_exact_with_exact_depth():
    prob = make_problem(seed=3)
    obs = observe(prob)
    d = obs.z / prob.true_scale
    lin, info = dongsi_linear(obs.uv, prob.preint, prob.calib, CFG)
    front = in_front(info["landmarks_I0"], prob.calib, CFG)
    L_G = info["landmarks_I0"][front] @ lin.R_G_I0.T
    z = landmark_depths(L_G, lin.R_G_Ii, lin.p_G_Ii, prob.calib)
    factors = DepthFactors(d[front], depth_start(z, d[front], shift=False), shift=False)
    uv = obs.uv[front]
    ba = refine_features("dep_const", uv, prob.preint, lin, L_G, prob.calib, CFG,
                         scale_px(uv, prob), factors, metric=False)  # fmt: skip
    assert not isinstance(ba, Failure), ba
    assert angle_deg(ba.refined.g_I0, prob.g_I0) < 0.01
    assert np.linalg.norm(ba.refined.v_I0 - prob.v_I0) < 0.002
    assert np.all(np.abs(ba.a / prob.true_scale - 1) < 1e-3) and np.all(ba.b == 0)
