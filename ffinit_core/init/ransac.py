"""RANSAC over the rows of the feature-free linear system (paper Alg. 1, DESIGN §5).

Each hypothesis is solved from ``ransac_samples_per_frame`` random samples of every frame;
a sample is an inlier when its unweighted 2-row residual norm is below tau and its point lies
in front of the camera that sees it with a small residual relative to its depth (see
MIN_DEPTH_M, MAX_ANGULAR_RESIDUAL). The winner has
the most inliers (ties: lower mean inlier residual) or, as in the paper's Alg. 1, the lowest
residual after a refit on its inliers (among hypotheses reaching the minimum inlier ratio:
the literal rule would prefer tiny inlier sets). The winner's inlier set is then refined by
refit and re-classification (LOCAL_REFITS). Hypotheses are processed in order, so "stop early
above 95 %" means: the first hypothesis over the ratio ends the search.

``run_ransac`` solves and scores all hypotheses of a chunk in compiled loops
(init/ransac_kernel.py: normal equations of every subset as masked sums of per-sample
blocks built once, the constrained solve, the inlier test); ``run_ransac_loop`` is the plain
numpy loop over the same random subsets, kept as the reference for tests and for the
benchmark's speed ratio. Both return the same result.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ffinit_core.init import checks
from ffinit_core.init import ransac_kernel as kern
from ffinit_core.init.linear import sample_depths, sample_residuals, solve_constrained
from ffinit_core.init.records import Failure, LinearSystem, RansacResult, Samples

_CHUNK = 48  # hypotheses per batch: early stops save work, chunks keep numpy efficient
_FIRST_CHUNK = 8
#: At most this many hypothesis x sample pairs per batch: with many samples (K = 2000 on 30
#: keyframes: 58000) a batch of 48 takes seconds, and ``progress`` (the cancellation
#: checkpoint) runs between batches. Batch sizes do not change the result (the subsets
#: come from one generator in order, ties go to the earlier hypothesis either way).
_CHUNK_PAIRS = 200_000

#: A sample counts as an inlier only if its point lies at least this far in front of the
#: camera that sees it (cheirality with a margin). The rows are metric, so shrinking the
#: point map towards C0 (s -> 0) leaves only the misfit of a quadratic to the IMU
#: translation, a few cm over 0.5 s: below tau for nearly every sample, outliers included.
#: Those collapsed hypotheses put the points next to (or behind) the cameras.
MIN_DEPTH_M = 0.1
#: ... and only if its residual, divided by that depth, stays below this (an angle in
#: normalized image units, ~6 px on the TUM-VI grid). tau is metric, so a map shrunk
#: towards C0 fits more samples below tau the smaller it gets; divided by depth the same
#: residuals grow instead. At the depths of indoor scenes (> 1.5 m) tau binds first.
MAX_ANGULAR_RESIDUAL = 0.02


def frame_groups(frame: np.ndarray) -> np.ndarray:
    """The samples grouped by frame: [max(frame) + 1, K_max] sample indices, row f the
    samples of frame f in their order, padded with M (one past the last sample)."""
    M = frame.shape[0]
    count = np.bincount(frame)
    order = np.argsort(frame, kind="stable")
    f_sorted = frame[order]
    rank = np.arange(M) - (np.cumsum(count) - count)[f_sorted]
    groups = np.full((count.size, int(count.max(initial=0))), M, dtype=np.intp)
    groups[f_sorted, rank] = order
    return groups


def _subsets_from_keys(
    frame: np.ndarray, keys: np.ndarray, per_frame: int, groups=None
) -> np.ndarray:
    """Boolean [B, M]: in every frame the per_frame samples with the smallest keys.

    One partition of the keys grouped by frame, [B, F, K_max], padded with +inf: the padding
    never lowers a frame's per_frame-th smallest key, and a frame with at most per_frame
    samples gets +inf or its largest key there, so it keeps all of them.
    groups: ``frame_groups(frame)`` when the caller has it.
    """
    groups = frame_groups(frame) if groups is None else groups
    if per_frame >= groups.shape[1]:
        return np.ones(keys.shape, dtype=bool)
    padded = np.concatenate([keys, np.full((keys.shape[0], 1), np.inf)], axis=1)
    kth = np.partition(padded[:, groups], per_frame - 1, axis=2)[:, :, per_frame - 1]
    return keys <= kth[:, frame]


def draw_subsets(frame: np.ndarray, iterations: int, per_frame: int, seed: int) -> np.ndarray:
    """Boolean [iterations, M]: per_frame random samples of every frame (all when fewer)."""
    rng = np.random.default_rng(seed)
    return _subsets_from_keys(frame, rng.random((iterations, frame.shape[0])), per_frame)


def inlier_mask(
    system: LinearSystem, X: np.ndarray, tau: float, res: np.ndarray | None = None
) -> np.ndarray:
    """Inliers [M] or [B,M]: 2-row residual norm < tau and, when the depth rows exist,
    depth > MIN_DEPTH_M and residual < MAX_ANGULAR_RESIDUAL * depth."""
    if res is None:
        res = sample_residuals(system, X)
    inl = res < tau  # NaN (singular hypothesis) -> False
    z = sample_depths(system, X)
    if z is not None:
        inl &= (z > MIN_DEPTH_M) & (res < MAX_ANGULAR_RESIDUAL * z)
    return inl


def _weighted(system: LinearSystem) -> tuple[np.ndarray, np.ndarray]:
    return system.A * system.weights[:, None], system.b * system.weights


#: Local optimisation of the winner: refit on its inliers, re-classify, at most this often.
LOCAL_REFITS = 3


class _Rows:
    """The system's arrays as the kernels take them (C-contiguous float64), the per-sample
    normal blocks built once (every hypothesis and refit is a masked sum of them), and the
    inlier test's constants."""

    def __init__(self, system: LinearSystem, tau: float):
        f64 = np.float64
        self.A = np.ascontiguousarray(system.A, f64)
        self.b = np.ascontiguousarray(system.b, f64)
        A_w, b_w = _weighted(system)
        self.A_w, self.b_w = np.ascontiguousarray(A_w, f64), np.ascontiguousarray(b_w, f64)
        self.outer, self.rhs = kern.sample_blocks(self.A_w, self.b_w)
        self.has_depth = system.depth_A is not None and system.depth_b is not None
        M = self.A.shape[0] // 2
        dA = system.depth_A if self.has_depth else np.zeros((M, self.A.shape[1]))
        db = system.depth_b if self.has_depth else np.zeros(M)
        self.depth = (np.ascontiguousarray(dA, f64), np.ascontiguousarray(db, f64))
        self.test = (float(tau), MIN_DEPTH_M, MAX_ANGULAR_RESIDUAL)

    def classify_args(self) -> tuple:
        return (self.A, self.b, *self.depth, self.has_depth)


def _finish(
    best_mask: np.ndarray,
    best_score: float,
    iterations: int,
    config,
    rows: _Rows | None = None,
    lam: float = math.nan,
):
    """The local refits of the winner (LO-RANSAC: refit on its inliers, re-classify until
    the set is stable, at most LOCAL_REFITS times; a refit's Newton starts at the multiplier
    λ of the system before: lam, the hypothesis', or the safe bracket when NaN) and the
    inlier-ratio check."""
    x = None
    M = best_mask.shape[0]
    min_ratio = config.accept.ransac_min_inlier_ratio
    if rows is not None:
        best_mask, x, has_x = kern.local_refit(
            rows.outer, rows.rhs, *rows.classify_args(), best_mask, float(config.gravity),
            float(lam), *rows.test, min_ratio * M, LOCAL_REFITS,
        )  # fmt: skip
        x = x if has_x else None
    ratio = float(best_mask.sum()) / M if M else 0.0
    fail = checks.gate(
        "lin.ransac_inliers",
        ratio,
        min_ratio,
        lambda: f"RANSAC inlier ratio {100 * ratio:.1f} % < {100 * min_ratio:g} %",
    )
    if fail is not None:
        return fail
    return RansacResult(best_mask, ratio, iterations, float(best_score), x)


def run_ransac(
    system: LinearSystem,
    samples: Samples,
    config,
    progress: Callable[[int, float], None] | None = None,
) -> RansacResult | Failure:
    """Batched RANSAC: every chunk of hypotheses solved and scored by the compiled kernels
    (init/ransac_kernel.py).

    progress(hypotheses so far, inlier ratio of the best so far) after every chunk (the
    evidence of the inlier check; it may raise to stop the search)."""
    tau = config.ransac.threshold
    rows = _Rows(system, tau)
    groups = frame_groups(samples.frame)
    M = len(samples)
    Q = config.ransac.iterations
    gravity = float(config.gravity)
    # drawn chunk by chunk from one generator: the same subsets as draw_subsets(Q) (numpy
    # fills arrays from the stream in order), without drawing those an early stop skips
    rng = np.random.default_rng(config.seed)
    by_residual = config.ransac.select == "residual"
    best = None  # (key tuple, mask, score, λ of the hypothesis)
    done = 0
    # a first small chunk: clean windows usually stop on their first hypotheses
    chunk = max(1, min(_CHUNK, _CHUNK_PAIRS // max(M, 1)))
    first = min(_FIRST_CHUNK, chunk)
    starts = [0, *range(first, Q, chunk)] if Q > first else [0]
    for q0, q1 in zip(starts, [*starts[1:], Q], strict=True):
        sub = _subsets_from_keys(
            samples.frame, rng.random((q1 - q0, M)), config.ransac.samples_per_frame, groups
        )
        X, lam = kern.solve_subsets(rows.outer, rows.rhs, sub, gravity)
        inl, _, cnt, mean_res = kern.score_hypotheses(*rows.classify_args(), X, *rows.test)
        over = np.flatnonzero(cnt > config.ransac.early_stop * M)
        stop = int(over[0]) + 1 if over.size else sub.shape[0]
        cnt, mean_res, inl = cnt[:stop], mean_res[:stop], inl[:stop]
        if by_residual:
            score = kern.refit_rms(rows.outer, rows.rhs, rows.A_w, rows.b_w, inl, gravity)
            # Alg. 1 literally prefers tiny inlier sets; only those that could pass compete
            score = np.where(cnt >= config.accept.ransac_min_inlier_ratio * M, score, np.inf)
            j = int(np.argmin(score))
            cand = ((score[j],), inl[j], float(score[j]), float(lam[j]))
        else:
            j = int(np.lexsort((mean_res, -cnt))[0])
            cand = ((-int(cnt[j]), mean_res[j]), inl[j], float(cnt[j]) / M, float(lam[j]))
        if best is None or cand[0] < best[0]:
            best = cand
        done = q0 + stop
        if progress is not None:
            progress(done, float(np.mean(best[1])) if M else 0.0)
        if over.size:
            break
    return _finish(best[1].copy(), best[2], done, config, rows, best[3])


def run_ransac_loop(system: LinearSystem, samples: Samples, config) -> RansacResult | Failure:
    """Reference implementation: one hypothesis at a time, same subsets and same choice."""
    A_w, b_w = _weighted(system)
    M = len(samples)
    subsets = draw_subsets(
        samples.frame, config.ransac.iterations, config.ransac.samples_per_frame, config.seed
    )
    tau = config.ransac.threshold
    best_key, best_mask, best_score, done = None, np.zeros(M, dtype=bool), 0.0, 0
    for q in range(config.ransac.iterations):
        rows = np.repeat(subsets[q], 2)
        try:
            x = solve_constrained(A_w[rows], b_w[rows], config.gravity)
        except np.linalg.LinAlgError:
            x = np.full(7, np.nan)
        res = sample_residuals(system, x)
        inl = inlier_mask(system, x, tau, res)
        cnt = int(inl.sum())
        done = q + 1
        if config.ransac.select == "residual":
            rows_i = np.repeat(inl, 2)
            try:
                xi = solve_constrained(A_w[rows_i], b_w[rows_i], config.gravity)
                rms = float(np.sqrt(np.mean((A_w[rows_i] @ xi - b_w[rows_i]) ** 2)))
            except np.linalg.LinAlgError:
                rms = np.inf
            ok = np.isfinite(rms) and cnt > 0 and cnt >= config.accept.ransac_min_inlier_ratio * M
            key, score = (rms if ok else np.inf,), rms
        else:
            mean_res = float(res[inl].mean()) if cnt else np.inf
            key, score = (-cnt, mean_res), cnt / M
        if best_key is None or key < best_key:
            best_key, best_mask, best_score = key, inl, score
        if cnt > config.ransac.early_stop * M:
            break
    return _finish(best_mask.copy(), best_score, done, config, _Rows(system, tau), math.nan)
