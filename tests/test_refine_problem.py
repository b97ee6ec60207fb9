"""Constructed refinement problems with exact truth, shared by the refinement tests.

A smooth handheld-like motion (~28° and ~0.4 m in 0.5 s) inside a box room, an IMU
synthesized from the motion's closed-form derivatives (optionally with biases and white
noise), pixels sampled on every keyframe and ray-cast into the room, the predicted points
expressed in C0 and divided by a known scale (globally, or per region), and a "linear"
start made by perturbing gravity, velocity and scale and propagating the keyframes with the
preintegration exactly as the linear stage does. The tests at the bottom check the builder
itself against its own truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from ffinit_core.imu import preintegrate_window
from ffinit_core.init.records import LinearSolution, Preintegration, Samples, Window
from ffinit_core.init.regions import assign_regions, compute_regions
from ffinit_core.models.base import Prediction
from ffinit_core.types import TUMVI_IMU_NOISE, Calibration, ImuData, ImuNoise

G = 9.81
G_VEC = np.array([0.0, 0.0, G])
T0_NS = 1_000_000_000
ROOM_LO = np.array([-4.0, -4.0, -1.5])
ROOM_HI = np.array([4.5, 4.0, 2.0])


@dataclass
class GridCam:
    """Stand-in for camera.PinholeGrid (the TUM-VI model grid)."""

    fx: float = 309.816217031999
    fy: float = 309.817448030133
    cx: float = 259.0
    cy: float = 196.0
    width: int = 518
    height: int = 392
    name: str = "tumvi"

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])


def make_calib(noise: ImuNoise = TUMVI_IMU_NOISE) -> Calibration:
    T = np.eye(4)
    # Camera looking along the IMU's x axis, slightly rotated: a non-trivial R_I_C, p_I_C.
    base = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)
    T[:3, :3] = Rotation.from_rotvec([0.02, -0.03, 0.05]).as_matrix() @ base
    T[:3, 3] = [0.045, -0.012, 0.021]
    return Calibration(camera=None, T_I_C=T, imu_noise=noise)


class Motion:
    """R_G_I(t) = Exp(a(t)) R_base, p_G_I(t) sums of sines: closed-form derivatives."""

    def __init__(self, seed: int, shake: float = 0.0):
        rng = np.random.default_rng(seed)
        self.A = np.array([0.25, 0.25, 0.45])
        self.w = np.array([2.0, 2.4, 1.6]) * rng.uniform(0.8, 1.2, 3)
        self.phi = rng.uniform(0, 2 * np.pi, 3)
        self.P = np.array([0.35, 0.3, 0.15])
        self.wp = np.array([2.6, 2.2, 3.1]) * rng.uniform(0.8, 1.2, 3)
        self.php = rng.uniform(0, 2 * np.pi, 3)
        self.R_base = Rotation.from_rotvec([0, 0, rng.uniform(-0.3, 0.3)])
        # Optional hand shake: a faster sine (~1.4 Hz) whose acceleration separates the
        # scale from gravity and velocity inside 0.5 s.
        self.Q = shake * np.array([1.0, 0.8, 0.6])
        self.wq = np.array([9.0, 8.0, 10.0]) * rng.uniform(0.9, 1.1, 3)
        self.phq = rng.uniform(0, 2 * np.pi, 3)

    def rot(self, t: np.ndarray) -> Rotation:
        a = self.A * np.sin(np.outer(np.atleast_1d(t), self.w) + self.phi)
        return Rotation.from_rotvec(a) * self.R_base

    def _sines(self, t: np.ndarray, order: int) -> np.ndarray:
        out = 0.0
        for amp, w, ph in ((self.P, self.wp, self.php), (self.Q, self.wq, self.phq)):
            arg = np.outer(np.atleast_1d(t), w) + ph + order * np.pi / 2
            out = out + amp * w**order * np.sin(arg)
        return out

    def pos(self, t: np.ndarray) -> np.ndarray:
        return self._sines(t, 0)

    def vel(self, t: np.ndarray) -> np.ndarray:
        return self._sines(t, 1)

    def acc(self, t: np.ndarray) -> np.ndarray:
        return self._sines(t, 2)

    def gyro(self, t: np.ndarray, h: float = 1e-5) -> np.ndarray:
        """Body angular rate: Log(R(t-h)^T R(t+h)) / 2h (error ~h², ~1e-11 rad/s)."""
        return (self.rot(t - h).inv() * self.rot(t + h)).as_rotvec() / (2 * h)


def raycast(origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Distance along unit-free rays dirs [M,3] from origin to the inside of the room box."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t_hi = (ROOM_HI - origin) / dirs
        t_lo = (ROOM_LO - origin) / dirs
    t = np.where(dirs > 0, t_hi, np.where(dirs < 0, t_lo, np.inf))
    return t.min(axis=1)


@dataclass
class Problem:
    window: Window
    preint: Preintegration
    samples: Samples
    linear: LinearSolution
    calib: Calibration
    camera: GridCam
    imu: ImuData
    true_scale: float
    region_scales: np.ndarray | None
    R_G_Ii: np.ndarray  # truth, world yaw, origin at I0
    p_G_Ii: np.ndarray
    v_G_Ii: np.ndarray
    g_I0: np.ndarray
    v_I0: np.ndarray
    b_g: np.ndarray
    b_a: np.ndarray
    motion: Motion
    extra: dict = field(default_factory=dict)

    def T_G_C(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        R = self.R_G_Ii[i] @ self.calib.R_I_C
        return R, self.R_G_Ii[i] @ self.calib.p_I_C + self.p_G_Ii[i]


def gram_schmidt_R_G_I0(g_I0: np.ndarray) -> np.ndarray:
    """R_G_I0 with G's z along g_I0 (yaw fixed by I0's x axis), as the linear stage does."""
    z = g_I0 / np.linalg.norm(g_I0)
    x = np.array([1.0, 0, 0]) - z[0] * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])  # rows: G axes in I0 -> R_G_I0


def propagate(pre: Preintegration, R_G_I0, v_G_I0, g_G=G_VEC):
    dt = pre.dt_s[:, None]
    R = R_G_I0 @ pre.R_I0_Ii
    p = v_G_I0 * dt - 0.5 * g_G * dt**2 + pre.alpha_I0 @ R_G_I0.T
    v = v_G_I0 - g_G * dt + pre.beta_I0 @ R_G_I0.T
    return R, p, v


def make_problem(
    seed: int = 0,
    K: int = 100,
    n_kf: int = 5,
    window_s: float = 0.5,
    imu_noise: bool = False,
    biases: bool = False,
    pixel_noise_px: float = 0.0,
    region_scales: np.ndarray | None = None,
    grid_n: int = 3,
    perturb: bool = True,
    true_scale: float = 2.5,
    noise: ImuNoise = TUMVI_IMU_NOISE,
    bias_g: np.ndarray | None = None,
    bias_a: np.ndarray | None = None,
    shake: float = 0.0,
    conf: float | None = None,
    noise_seed: int | None = None,
) -> Problem:
    rng = np.random.default_rng(1000 + seed)  # geometry
    nrng = np.random.default_rng(2000 + seed if noise_seed is None else 10_000 + noise_seed)
    motion = Motion(seed, shake)
    calib = make_calib(noise)
    cam = GridCam()
    t_start = 0.3
    t_kf = np.linspace(t_start, t_start + window_s, n_kf)
    t_kf_ns = T0_NS + np.round(t_kf * 1e9).astype(np.int64)

    # IMU at 200 Hz covering the window with margin.
    rate = noise.rate_hz
    t_imu = np.arange(0.0, t_start + window_s + 0.2, 1.0 / rate)
    Rw = motion.rot(t_imu)
    gyro = motion.gyro(t_imu)
    accel = Rw.inv().apply(motion.acc(t_imu) + G_VEC)
    b_g = np.zeros(3) if not biases else np.array([-0.002, 0.025, 0.082])
    b_a = np.zeros(3) if not biases else np.array([-0.024, 0.121, 0.075])
    if bias_g is not None:
        b_g = np.asarray(bias_g, float)
    if bias_a is not None:
        b_a = np.asarray(bias_a, float)
    gyro = gyro + b_g
    accel = accel + b_a
    if imu_noise:
        gyro = gyro + noise.gyro_noise * np.sqrt(rate) * nrng.standard_normal(gyro.shape)
        accel = accel + noise.accel_noise * np.sqrt(rate) * nrng.standard_normal(accel.shape)
    imu = ImuData(T0_NS + np.round(t_imu * 1e9).astype(np.int64), gyro, accel)
    pre = preintegrate_window(imu, t_kf_ns, np.zeros(3), np.zeros(3), noise, G)

    # Truth relative to I0 (world yaw kept; origin at I0).
    R_w = motion.rot(t_kf).as_matrix()
    p_w = motion.pos(t_kf)
    v_w = motion.vel(t_kf)
    R_G_Ii, p_G_Ii, v_G_Ii = R_w, p_w - p_w[0], v_w
    R_I_C, p_I_C = calib.R_I_C, calib.p_I_C

    # Samples of frames 1..N-1: a jittered grid of pixels, ray-cast into the room.
    side = int(np.ceil(np.sqrt(K)))
    frames, pix, pts = [], [], []
    for i in range(1, n_kf):
        gu, gv = np.meshgrid(np.arange(side), np.arange(side))
        u = (gu.ravel()[:K] + rng.uniform(0.1, 0.9, K)) * cam.width / side
        v = (gv.ravel()[:K] + rng.uniform(0.1, 0.9, K)) * cam.height / side
        rays_C = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones(K)], 1)
        R_G_C = R_G_Ii[i] @ R_I_C
        o = R_G_Ii[i] @ p_I_C + p_w[i]
        d = rays_C @ R_G_C.T
        P_w = o + raycast(o, d)[:, None] * d
        frames.append(np.full(K, i))
        pix.append(np.stack([u, v], 1))
        pts.append(P_w)
    frame = np.concatenate(frames)
    pixel = np.concatenate(pix)
    P_world = np.concatenate(pts)
    R_G_C0 = R_G_Ii[0] @ R_I_C
    o0 = R_G_Ii[0] @ p_I_C + p_w[0]
    P_C0 = (P_world - o0) @ R_G_C0  # metric points in C0
    p_bar = P_C0 / true_scale
    if region_scales is not None:
        region_scales = np.asarray(region_scales, float)
        # Fixed point: regions from the predicted points, each divided by its region's scale.
        idx = compute_regions(p_bar, grid_n).index
        for _ in range(5):
            p_bar = P_C0 / region_scales[idx][:, None]
            new = compute_regions(p_bar, grid_n).index
            if np.array_equal(new, idx):
                break
            idx = new
        keep = compute_regions(p_bar, grid_n).index == idx
        frame, pixel, p_bar, P_world = frame[keep], pixel[keep], p_bar[keep], P_world[keep]
    conf_k = rng.uniform(1.0, 3.0, frame.shape[0]) if conf is None else np.full(len(frame), conf)
    measured = pixel + pixel_noise_px / conf_k[:, None] * nrng.standard_normal(pixel.shape)
    uv = np.stack([(measured[:, 0] - cam.cx) / cam.fx, (measured[:, 1] - cam.cy) / cam.fy], 1)
    samples = Samples(frame, measured, uv, p_bar.astype(np.float64), conf_k)

    g_I0 = R_G_Ii[0].T @ G_VEC
    v_I0 = R_G_Ii[0].T @ v_G_Ii[0]
    if perturb:
        tilt = Rotation.from_rotvec(np.radians(1.0) * np.array([0.6, -0.8, 0.0])).as_matrix()
        g_lin = tilt @ g_I0
        v_lin = v_I0 + np.array([0.04, -0.03, 0.02])
        s_lin = true_scale * 1.05
    else:
        g_lin, v_lin, s_lin = g_I0, v_I0, true_scale
    R_G_I0_lin = gram_schmidt_R_G_I0(g_lin)
    R_l, p_l, v_l = propagate(pre, R_G_I0_lin, R_G_I0_lin @ v_lin)
    linear = LinearSolution(s_lin, v_lin, g_lin, R_G_I0_lin, R_l, p_l, v_l, 0.0)
    window = Window(int(t_kf_ns[-1]), int(t_kf_ns[0]), np.arange(n_kf), t_kf_ns, 28.0)
    return Problem(
        window, pre, samples, linear, calib, cam, imu, true_scale, region_scales,
        R_G_Ii, p_G_Ii, v_G_Ii, g_I0, v_I0, b_g, b_a, motion,
        {"P_world": P_world, "p_w0": p_w[0]},
    )  # fmt: skip


def truth_as_linear(prob: Problem) -> LinearSolution:
    """The exact states in the world frame as the refinement's start (same gauge as truth)."""
    return LinearSolution(
        prob.true_scale, prob.v_I0, prob.g_I0, prob.R_G_Ii[0], prob.R_G_Ii, prob.p_G_Ii,
        prob.v_G_Ii, 0.0,
    )  # fmt: skip


def make_tracks(prob: Problem, n_tracks: int = 80, pixel_noise_px: float = 0.0, seed: int = 0):
    """Features born in keyframe 0: jittered grid pixels, ray-cast, projected into every
    keyframe. Returns (pixels [T,N,2], valid [T,N], landmarks in G relative to I0 [T,3])."""
    rng = np.random.default_rng(seed + 77)
    cam = prob.camera
    side = int(np.ceil(np.sqrt(n_tracks)))
    gu, gv = np.meshgrid(np.arange(side), np.arange(side))
    u = (gu.ravel()[:n_tracks] + rng.uniform(0.2, 0.8, n_tracks)) * cam.width / side
    v = (gv.ravel()[:n_tracks] + rng.uniform(0.2, 0.8, n_tracks)) * cam.height / side
    R_G_C0, p_G_C0 = prob.T_G_C(0)
    rays = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u)], 1)
    d = rays @ R_G_C0.T
    o = p_G_C0 + prob.extra["p_w0"]
    L = o + raycast(o, d)[:, None] * d - prob.extra["p_w0"]
    n_kf = prob.R_G_Ii.shape[0]
    px = np.zeros((n_tracks, n_kf, 2))
    valid = np.zeros((n_tracks, n_kf), bool)
    for i in range(n_kf):
        R, p = prob.T_G_C(i)
        P = (L - p) @ R
        q = np.stack([cam.fx * P[:, 0] / P[:, 2] + cam.cx, cam.fy * P[:, 1] / P[:, 2] + cam.cy], 1)
        px[:, i] = q + (pixel_noise_px * rng.standard_normal(q.shape) if i > 0 else 0.0)
        valid[:, i] = (P[:, 2] > 0.1) & (q[:, 0] >= 0) & (q[:, 0] < cam.width)
        valid[:, i] &= (q[:, 1] >= 0) & (q[:, 1] < cam.height)
    px[:, 0] = np.stack([u, v], 1)
    return px, valid, L


def make_prediction0(prob: Problem, scale_map=None) -> Prediction:
    """Organised point map of keyframe 0 (C0, divided by the true scale), conf 2."""
    cam = prob.camera
    vv, uu = np.mgrid[0 : cam.height, 0 : cam.width].astype(np.float64)
    rays = np.stack([(uu - cam.cx) / cam.fx, (vv - cam.cy) / cam.fy, np.ones_like(uu)], -1)
    R_G_C0, p_G_C0 = prob.T_G_C(0)
    d = rays.reshape(-1, 3) @ R_G_C0.T
    o = p_G_C0 + prob.extra["p_w0"]
    depth = raycast(o, d)  # along rays with z = 1: the z coordinate in C0
    P = rays.reshape(-1, 3) * depth[:, None] / prob.true_scale
    pts = P.reshape(1, cam.height, cam.width, 3).astype(np.float32)
    conf = np.full((1, cam.height, cam.width), 2.0, np.float32)
    return Prediction(pts, conf, "constructed", {"true_scale": prob.true_scale})


# --------------------------------------------------------------------- builder self-checks
def test_truth_reprojects_exactly_onto_the_sampled_pixels():
    prob = make_problem(seed=3)
    s = prob.samples
    for i in range(1, 5):
        m = s.frame == i
        P_G = s.points_C0[m] * prob.true_scale @ prob.T_G_C(0)[0].T + prob.T_G_C(0)[1]
        R, p = prob.T_G_C(i)
        P = (P_G - p) @ R
        px = P[:, :2] / P[:, 2:] * [prob.camera.fx, prob.camera.fy] + [259.0, 196.0]
        assert np.abs(px - s.pixel[m]).max() < 1e-9


def test_noise_free_preintegration_reproduces_the_true_keyframes():
    prob = make_problem(seed=1, perturb=False)
    R, p, v = propagate(prob.preint, prob.R_G_Ii[0], prob.v_G_Ii[0])
    # midpoint rule at 200 Hz on this motion (~1 rad/s², 2 m/s²): ~1e-5 m over 0.5 s
    assert np.abs(p - prob.p_G_Ii).max() < 3e-5
    assert np.abs(v - prob.v_G_Ii).max() < 1e-4
    assert np.abs(R - prob.R_G_Ii).max() < 2e-5


def test_regional_points_are_divided_by_their_regions_scale():
    scales = np.linspace(0.9, 1.1, 9) * 2.5
    prob = make_problem(seed=2, region_scales=scales)
    idx = assign_regions(compute_regions(prob.samples.points_C0, 3), prob.samples.points_C0)
    P_C0 = (prob.extra["P_world"] - prob.T_G_C(0)[1] - prob.extra["p_w0"]) @ prob.T_G_C(0)[0]
    ratio = np.linalg.norm(P_C0, axis=1) / np.linalg.norm(prob.samples.points_C0, axis=1)
    assert np.allclose(ratio, scales[idx], rtol=1e-9)
    assert len(prob.samples) > 0.95 * 400
