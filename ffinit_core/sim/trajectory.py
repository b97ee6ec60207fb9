"""Trajectories of the simulated IMU: a seeded handheld generator, a handheld figure-eight,
and replay of a real one.

All return an ``SE3Spline`` of T_G_I with t = 0 at the start of the sequence.

The handheld generator is tuned to TUM-VI room1 (../shared/data/README.md): ~1.06 m/s mean
speed, ~76 deg/s mean angular rate, ~20-30 deg and ~0.5 m per 0.5 s, a 3.7 x 2.6 x 1 m working
volume, with the camera's optical axis kept near horizontal so it looks at the walls.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ffinit_core.errors import DataError
from ffinit_core.io.groundtruth import read_groundtruth_csv
from ffinit_core.sim.spline import SE3Spline, fit_spline, knot_grid
from ffinit_core.types import NS_PER_S

HANDHELD_KNOT_S = 0.1
REPLAY_KNOT_S = 0.15  # smooth enough for the 1e-4 preintegration check, < 0.5 mm off mocap
#: Working volume of the handheld motion (x, y, z extents in metres), centred at VOLUME_CENTRE.
VOLUME = np.array([3.7, 2.6, 1.0])
VOLUME_CENTRE = np.array([0.0, 0.0, 1.3])
# Camera looking along +x of G with its x axis along -y and y axis down: yaw 0 of the rig.
_R_G_CBASE = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

POS_TEMPO = 2.6  # frequency multipliers tuned so the statistics match room1
ANG_TEMPO = 2.4
# (frequency Hz, amplitude) per channel; each sinusoid gets a seeded phase and +-25 % jitter.
_POS_WAVES = {
    0: [(0.035, 1.6), (0.09, 0.6), (0.21, 0.25), (0.5, 0.05)],
    1: [(0.045, 1.1), (0.12, 0.45), (0.27, 0.18), (0.6, 0.04)],
    2: [(0.07, 0.35), (0.18, 0.12), (0.4, 0.05), (0.9, 0.015)],
}
_ANG_WAVES = {  # degrees
    "yaw": [(0.03, 90.0), (0.11, 45.0), (0.33, 14.0), (0.8, 3.0)],
    "pitch": [(0.09, 12.0), (0.3, 6.0), (0.9, 2.0)],
    "roll": [(0.07, 8.0), (0.35, 4.0), (1.1, 1.5)],
}


def _waves(
    rng: np.random.Generator, spec: list[tuple[float, float]], t: np.ndarray, tempo: float
) -> np.ndarray:
    out = np.zeros_like(t)
    for f, a in spec:
        f_j = f * rng.uniform(0.75, 1.25) * tempo
        a_j = a * rng.uniform(0.75, 1.25)
        out += a_j * np.sin(2 * np.pi * f_j * t + rng.uniform(0, 2 * np.pi))
    return out


def handheld(seed: int, duration_s: float, R_I_C: np.ndarray) -> SE3Spline:
    """A smooth seeded handheld motion of duration_s seconds (T_G_I spline).

    Position: sums of sinusoids per axis, softly clamped into VOLUME with tanh; camera
    orientation: yaw, small pitch and roll (sums of sinusoids) about a horizontal optical
    axis; the IMU orientation follows through the rig's R_I_C.
    """
    rng = np.random.default_rng(seed)
    t0, n = knot_grid(0.0, duration_s, HANDHELD_KNOT_S)
    tau = t0 + (np.arange(n) - 1.0) * HANDHELD_KNOT_S
    half = VOLUME / 2
    p = np.stack(
        [half[k] * np.tanh(_waves(rng, _POS_WAVES[k], tau, POS_TEMPO) / half[k]) for k in range(3)]
    )
    p = p.T + VOLUME_CENTRE
    yaw = np.radians(_waves(rng, _ANG_WAVES["yaw"], tau, ANG_TEMPO)) + rng.uniform(0, 2 * np.pi)
    pitch = np.radians(_waves(rng, _ANG_WAVES["pitch"], tau, ANG_TEMPO))
    roll = np.radians(_waves(rng, _ANG_WAVES["roll"], tau, ANG_TEMPO))
    R_yaw = Rotation.from_euler("z", yaw[:, None])
    R_cam = Rotation.from_euler("xz", np.stack([pitch, roll], -1))  # about camera x, then z
    R_G_C = R_yaw * Rotation.from_matrix(_R_G_CBASE) * R_cam
    R_G_I = R_G_C * Rotation.from_matrix(R_I_C).inv()
    return SE3Spline(t0, HANDHELD_KNOT_S, R_G_I, p)


def figure_eight(
    seed: int,
    duration_s: float,
    R_I_C: np.ndarray,
    size_m: tuple[float, float] = (0.6, 0.3),
    period_s: float = 4.0,
    pitch_deg: float = 0.0,
    yaw_amp_deg: float = 25.0,
) -> SE3Spline:
    """A handheld figure-eight (the paper's self-collected motion, designed for initialization)
    in the vertical plane facing the camera: a lemniscate of Gerono

        lateral = W/2 sin(s),   vertical = H/2 sin(2 s),   s = 2 pi t / period + wobble,

    (size_m = [W, H]) with the device turned along with the hand: yaw = yaw_amp cos(s), pitch
    = pitch_deg + yaw_amp/2 cos(2 s), a little roll, hand tremor (mm, ~1.5 Hz) and a slow
    drift of the figure's centre. The heading (camera looking horizontally, +-yaw) is seeded.
    """
    rng = np.random.default_rng([seed, 11])
    t0, n = knot_grid(0.0, duration_s, HANDHELD_KNOT_S)
    tau = t0 + (np.arange(n) - 1.0) * HANDHELD_KNOT_S
    omega = 2 * np.pi / (period_s * rng.uniform(0.9, 1.1))
    s = omega * tau + rng.uniform(0, 2 * np.pi)
    s += 0.25 * np.sin(2 * np.pi * 0.07 * tau + rng.uniform(0, 2 * np.pi))  # uneven pace
    heading = rng.uniform(0, 2 * np.pi)
    fwd = np.array([np.cos(heading), np.sin(heading), 0.0])
    left = np.array([-np.sin(heading), np.cos(heading), 0.0])
    lateral = size_m[0] / 2 * np.sin(s)
    vertical = size_m[1] / 2 * np.sin(2 * s)
    depth = 0.05 * np.sin(s + rng.uniform(0, 2 * np.pi))
    drift = [0.15 * np.sin(2 * np.pi * f * tau + rng.uniform(0, 2 * np.pi)) for f in (0.03, 0.04)]
    tremor = [0.002 * np.sin(2 * np.pi * rng.uniform(1.2, 1.8) * tau + rng.uniform(0, 6.3))
              for _ in range(3)]  # fmt: skip
    p = (
        np.array([0.0, 0.0, 1.4])
        + np.outer(lateral + drift[0], left)
        + np.outer(depth + drift[1], fwd)
        + np.outer(vertical, [0.0, 0.0, 1.0])
        + np.stack(tremor, -1)
    )
    amp = np.radians(yaw_amp_deg)
    yaw = heading + amp * np.cos(s)
    pitch = np.radians(pitch_deg) + amp / 2 * np.cos(2 * s)
    roll = np.radians(4.0) * np.sin(s + rng.uniform(0, 2 * np.pi))
    # About the camera x axis (y down), a positive angle turns the optical axis up.
    R_cam = Rotation.from_euler("xz", np.stack([pitch, roll], -1))
    R_G_C = Rotation.from_euler("z", yaw[:, None]) * Rotation.from_matrix(_R_G_CBASE) * R_cam
    R_G_I = R_G_C * Rotation.from_matrix(R_I_C).inv()
    return SE3Spline(t0, HANDHELD_KNOT_S, R_G_I, p)


def replay(gt_file: Path | str, start_s: float, duration_s: float) -> SE3Spline:
    """Spline through a real pose trajectory from start_s (s after its first sample) for
    duration_s seconds; t = 0 of the spline is at start_s."""
    gt = read_groundtruth_csv(gt_file)
    t_ns, p, q = gt.t_ns, gt.p_G_I, gt.q_G_I
    t = (t_ns - t_ns[0]) / NS_PER_S
    if start_s < 0 or start_s + duration_s > t[-1]:
        raise DataError(
            gt_file,
            None,
            f"a trajectory covering [{start_s}, {start_s + duration_s}] s",
            f"{t[-1]:.2f} s of poses",
        )
    margin = 3 * REPLAY_KNOT_S
    sel = (t >= start_s - margin) & (t <= start_s + duration_s + margin)
    t_rel = t[sel] - start_s
    R = Rotation.from_quat(q[sel])
    return fit_spline(t_rel, R, p[sel], REPLAY_KNOT_S)


def motion_stats(spline: SE3Spline, t0_s: float, t1_s: float, rate_hz: float = 200.0) -> dict:
    """Mean speed [m/s], mean angular rate [deg/s], median rotation [deg] and travel [m] per
    0.5 s, and the extent [m] of a trajectory: the numbers ../shared/data/README.md gives
    for TUM-VI room1."""
    t = np.arange(t0_s, t1_s, 1.0 / rate_hz)
    p = spline.position(t)
    speed = np.linalg.norm(spline.velocity(t), axis=1)
    rate = np.degrees(np.linalg.norm(spline.omega_body(t), axis=1))
    k = int(round(0.5 * rate_hz))
    R = spline.rotation(t)
    rot = np.degrees((R[:-k].inv() * R[k:]).magnitude())
    travel = np.linalg.norm(p[k:] - p[:-k], axis=1)
    return {
        "mean_speed": float(speed.mean()),
        "mean_rate_deg": float(rate.mean()),
        "median_rot_05_deg": float(np.median(rot)),
        "median_travel_05": float(np.median(travel)),
        "extent": (p.max(0) - p.min(0)).tolist(),
    }
