"""The visual-inertial fixed-lag graph (gtsam 4.3.0 ``IncrementalFixedLagSmoother``).

Variables: per keyframe k, X(k) = T_G_Ik (Pose3), V(k) = v_G_Ik, B(k) (ConstantBias, vector
[b_a, b_g]); per landmark l, L(l) = P_G (Point3). Factors:

- the start prior on X(0), V(0), B(0): one joint Gaussian with the initializer's 15x15
  covariance (cross-correlations kept), a LinearContainerFactor around the start state.
  Like OpenVINS's filter the tracker trusts the initializer's covariance: inflating it lets
  the tracker absorb a wrong start (docs/tracking.md);
- CombinedImuFactor between consecutive keyframes (the bias random walk is inside);
- GenericProjectionFactorCal3_S2 (body_P_sensor = T_I_C, so the pose key is the IMU pose)
  per landmark observation, robust (Cauchy or Huber) on track_sigma px, Block reweighting
  (the 2-row pixel error's norm). Smart factors are not used: gtsam refuses a robust noise
  model on them, and a fixed-lag smoother would have to remove and re-add them every update.

Timestamps: a keyframe's keys at its time, a landmark at its newest observation; after each
update the smoother marginalizes every key with timestamp < newest − lag (strict), so a
landmark lives as long as it is observed and leaves with the last keyframe that saw it.
A track becomes a landmark when it has track_min_obs keyframe observations inside the window
and triangulates (``triangulation``), with all of them at once; later observations add one
factor each after a gate (track_gate px) against the IMU-predicted pose.
"""

from __future__ import annotations

import gtsam
import numpy as np

from ffinit_core.options import TrackOptions
from ffinit_core.track.solver import FixedLagSolver
from ffinit_core.track.timing import now
from ffinit_core.track.triangulation import triangulate
from ffinit_core.types import NS_PER_S

#: covariance order of the project (rot, pos, vel, b_g, b_a) -> gtsam's (rot, pos, vel, b_a, b_g)
TO_GTSAM = np.r_[0:9, 12:15, 9:12]


def X(k: int) -> int:
    return gtsam.symbol("x", k)


def V(k: int) -> int:
    return gtsam.symbol("v", k)


def B(k: int) -> int:
    return gtsam.symbol("b", k)


def L(j: int) -> int:
    return gtsam.symbol("l", j)


#: the prior's blocks in the project order and the option inflating each (position: none,
#: as OpenVINS's DynamicInitializer)
INFLATED_BLOCKS = ((slice(0, 3), "inflation_ori"), (slice(6, 9), "inflation_vel"),
                   (slice(9, 12), "inflation_bg"), (slice(12, 15), "inflation_ba"))  # fmt: skip


def prior_covariance(cov: np.ndarray, opts: TrackOptions) -> np.ndarray:
    """The start prior's covariance [15,15] from the initializer's, as OpenVINS builds it:
    each diagonal block (orientation, velocity, b_g, b_a) times its factor, the
    cross-covariances kept (the sum of the covariance and a PSD block diagonal: still
    positive definite), then all of it times track_prior_inflation."""
    out = np.array(cov, float, copy=True)
    for block, name in INFLATED_BLOCKS:
        out[block, block] *= float(getattr(opts, name))
    out *= float(opts.prior_inflation)
    return 0.5 * (out + out.T)


def joint_prior(
    pose: gtsam.Pose3, vel: np.ndarray, bias: gtsam.imuBias.ConstantBias, cov: np.ndarray
) -> gtsam.LinearContainerFactor:
    """Gaussian prior on (X(0), V(0), B(0)) with covariance cov [15,15] in the project order.

    Whitened Jacobian A = chol(Σ⁻¹)ᵀ (AᵀA = Σ⁻¹) split into the three blocks; the
    LinearContainerFactor evaluates it at localCoordinates(start, current).
    """
    cov_g = np.asarray(cov, float)[np.ix_(TO_GTSAM, TO_GTSAM)]
    cov_g = 0.5 * (cov_g + cov_g.T)
    A = np.linalg.cholesky(np.linalg.inv(cov_g)).T
    jf = gtsam.JacobianFactor(
        X(0), A[:, 0:6], V(0), A[:, 6:9], B(0), A[:, 9:15], np.zeros(15),
        gtsam.noiseModel.Unit.Create(15),
    )  # fmt: skip
    lin = gtsam.Values()
    lin.insert(X(0), pose)
    lin.insert(V(0), np.asarray(vel, float))
    lin.insert(B(0), bias)
    return gtsam.LinearContainerFactor(jf, lin)


def _noise(opts: TrackOptions) -> gtsam.noiseModel.Base:
    base = gtsam.noiseModel.Isotropic.Sigma(2, opts.sigma_px)
    est = gtsam.noiseModel.mEstimator
    if opts.robust_loss == "huber":
        return gtsam.noiseModel.Robust.Create(est.Huber.Create(opts.robust_k), base)
    if opts.robust_loss == "cauchy":
        return gtsam.noiseModel.Robust.Create(est.Cauchy.Create(opts.robust_k), base)
    return base


class VioSmoother:
    """Keyframe-by-keyframe fixed-lag VIO graph: ``start`` once, then ``add_keyframe``.

    K [3,3] of the model grid; T_I_C [4,4]. Per-track keyframe observations are kept here
    (``tracks``: id -> [(keyframe, pixel)]), only for tracks alive in the last keyframe, so
    the state is bounded by the lag and the feature count however long it runs.
    """

    def __init__(self, K: np.ndarray, T_I_C: np.ndarray, opts: TrackOptions):
        self.opts = opts
        self.K = np.asarray(K, float)
        self.cal = gtsam.Cal3_S2(self.K[0, 0], self.K[1, 1], 0.0, self.K[0, 2], self.K[1, 2])
        self.T_I_C = np.asarray(T_I_C, float)
        self.body_P_cam = gtsam.Pose3(self.T_I_C)
        self.noise = _noise(opts)
        self.solver = FixedLagSolver(opts.lag_s, opts.relinearize_threshold)
        self.k = -1
        self.t0_ns = 0
        self.kf_t: dict[int, float] = {}  # keyframe in the window -> time [s]
        self.tracks: dict[int, list[tuple[int, np.ndarray]]] = {}  # track id -> (kf, px)
        self.landmark_of: dict[int, int] = {}  # track id -> landmark index
        self.lm_time: dict[int, float] = {}  # landmark in the window -> newest observation [s]
        self.next_lm = 0
        self.last_build_ms = np.zeros(2)  # (wall, cpu) of the last factor construction
        self.last_update_ms = np.zeros(2)  # (wall, cpu): update(s) + calculateEstimate

    @property
    def estimate(self) -> gtsam.Values:
        """The latest estimate of every key in the window."""
        return self.solver.estimate

    def t_s(self, t_ns: int) -> float:
        return (int(t_ns) - self.t0_ns) / NS_PER_S

    def newest(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(T_G_I [4,4], v_G_I [3], b_g [3], b_a [3]) of the newest keyframe."""
        e, k = self.estimate, self.k
        b = e.atConstantBias(B(k))
        return (e.atPose3(X(k)).matrix(), np.asarray(e.atVector(V(k))), b.gyroscope(),
                b.accelerometer())  # fmt: skip

    def start(self, t_ns: int, T_G_I: np.ndarray, v: np.ndarray, b_g, b_a, cov: np.ndarray):
        """Keyframe 0 at the initializer's newest state, its covariance as the prior."""
        self.t0_ns = int(t_ns)
        self.k = 0
        pose = gtsam.Pose3(np.asarray(T_G_I, float))
        bias = gtsam.imuBias.ConstantBias(np.asarray(b_a, float), np.asarray(b_g, float))
        graph = gtsam.NonlinearFactorGraph()
        graph.add(joint_prior(pose, v, bias, prior_covariance(cov, self.opts)))
        values = gtsam.Values()
        values.insert(X(0), pose)
        values.insert(V(0), np.asarray(v, float))
        values.insert(B(0), bias)
        self.kf_t[0] = 0.0
        self._update(graph, values, {X(0): 0.0, V(0): 0.0, B(0): 0.0})

    def add_keyframe(
        self,
        t_ns: int,
        pim: gtsam.PreintegratedCombinedMeasurements,
        ids: np.ndarray,
        px: np.ndarray,
    ) -> dict:
        """One keyframe: the IMU factor from the previous one, observations of the live
        tracks (ids [n], px [n,2]), new landmarks; one smoother update. Returns counts."""
        tic = now()
        opts = self.opts
        kp, k = self.k, self.k + 1
        t = self.t_s(t_ns)
        e = self.estimate
        bias = e.atConstantBias(B(kp))
        pred = pim.predict(gtsam.NavState(e.atPose3(X(kp)), e.atVector(V(kp))), bias)
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        values.insert(X(k), pred.pose())
        values.insert(V(k), pred.velocity())
        values.insert(B(k), bias)
        stamps = {X(k): t, V(k): t, B(k): t}
        graph.add(gtsam.CombinedImuFactor(X(kp), V(kp), X(k), V(k), B(kp), B(k), pim))
        self.k = k
        self.kf_t[k] = t
        T_pred = pred.pose().matrix()
        T_C = T_pred @ self.T_I_C
        n_obs = n_new = 0
        seen = set()
        candidates = []
        for tid, uv in zip(ids.tolist(), np.asarray(px, float), strict=True):
            seen.add(tid)
            self.tracks.setdefault(tid, []).append((k, uv))
            lm = self.landmark_of.get(tid)
            if lm is None or lm not in self.lm_time:
                candidates.append(tid)
                continue
            P_C = T_C[:3, :3].T @ (e.atPoint3(L(lm)) - T_C[:3, 3])
            ok = P_C[2] > opts.min_depth_m
            if ok:
                ok = np.linalg.norm((self.K @ P_C)[:2] / P_C[2] - uv) < opts.gate_px
            if ok:
                graph.add(self._projection(uv, k, lm))
                stamps[L(lm)] = t
                self.lm_time[lm] = t
                n_obs += 1
            else:  # the association broke: the track's history restarts here
                self.landmark_of.pop(tid)
                self.tracks[tid] = [(k, uv)]
        for tid in [x for x in self.tracks if x not in seen]:  # tracks lost since
            del self.tracks[tid]
            self.landmark_of.pop(tid, None)
        poses = {j: e.atPose3(X(j)).matrix() for j in self.kf_t if j != k}
        poses[k] = T_pred
        for tid in candidates:
            obs = [(j, uv) for j, uv in self.tracks[tid] if j in poses]
            if len(obs) < opts.min_observations:
                continue
            T_G_C = np.stack([poses[j] @ self.T_I_C for j, _ in obs])
            P = triangulate(
                T_G_C[:, :3, :3], T_G_C[:, :3, 3], np.stack([uv for _, uv in obs]), self.K,
                opts.min_parallax_deg, opts.max_reproj_px, opts.min_depth_m, opts.max_depth_m,
            )  # fmt: skip
            if P is None:
                continue
            lm = self.next_lm
            self.next_lm += 1
            values.insert(L(lm), P)
            for j, uv in obs:
                graph.add(self._projection(uv, j, lm))
            stamps[L(lm)] = t
            self.lm_time[lm] = t
            self.landmark_of[tid] = lm
            n_obs += len(obs)
            n_new += 1
        # what this update marginalizes (the smoother's rule: timestamp < t - lag)
        cut = t - opts.lag_s
        for j in [j for j, tj in self.kf_t.items() if tj < cut]:
            del self.kf_t[j]
        for lm in [lm for lm, tl in self.lm_time.items() if tl < cut]:
            del self.lm_time[lm]
        for tid in list(self.tracks):  # observations of keyframes that left the window
            self.tracks[tid] = [(j, uv) for j, uv in self.tracks[tid] if j in self.kf_t]
        self.last_build_ms = 1e3 * (now() - tic)
        self._update(graph, values, stamps)
        return {"obs": n_obs, "new_landmarks": n_new, "landmarks": len(self.lm_time)}

    def _projection(self, uv: np.ndarray, k: int, lm: int) -> gtsam.GenericProjectionFactorCal3_S2:
        return gtsam.GenericProjectionFactorCal3_S2(
            uv, self.noise, X(k), L(lm), self.cal, self.body_P_cam
        )

    def _update(self, graph, values, stamps) -> None:
        tic = now()
        self.solver.update(graph, values, stamps, self.opts.extra_iterations)
        self.last_update_ms = 1e3 * (now() - tic)
