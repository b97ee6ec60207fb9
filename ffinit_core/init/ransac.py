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

``run_ransac`` solves all hypotheses of a chunk as one batched computation (normal equations
of every subset from one matrix product, then a batched constrained solve);
``run_ransac_loop`` is the plain loop over the same random subsets, kept as the reference
for tests and for the benchmark's speed ratio. Both return the same result.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ffinit_core.init import checks
from ffinit_core.init.linear import (
    normal_equations,
    sample_depths,
    sample_residuals,
    solve_constrained,
    solve_constrained_batch,
    solve_system,
)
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


def _subsets_from_keys(frame: np.ndarray, keys: np.ndarray, per_frame: int) -> np.ndarray:
    """Boolean [B, M]: in every frame the per_frame samples with the smallest keys."""
    mask = np.zeros(keys.shape, dtype=bool)
    for f in np.unique(frame):
        cols = np.flatnonzero(frame == f)
        if cols.size <= per_frame:
            mask[:, cols] = True
            continue
        kth = np.partition(keys[:, cols], per_frame - 1, axis=1)[:, per_frame - 1 : per_frame]
        mask[:, cols] = keys[:, cols] <= kth
    return mask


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


def _scores(res: np.ndarray, inl: np.ndarray):
    """(inlier count, mean inlier residual) per hypothesis from residuals [B, M]."""
    cnt = inl.sum(axis=1)
    mean_res = np.where(cnt > 0, np.where(inl, res, 0.0).sum(axis=1) / np.maximum(cnt, 1), np.inf)
    return cnt, mean_res


def _refit_rms(system, A_w, b_w, inl: np.ndarray, gravity: float) -> np.ndarray:
    """RMS weighted row residual over each hypothesis' inliers after refitting on them."""
    N, r = normal_equations(A_w, b_w, inl)
    X = solve_constrained_batch(N, r, gravity)
    R = (X @ A_w.T - b_w[None]) ** 2  # [B, 2M]
    R = R.reshape(R.shape[0], -1, 2).sum(axis=2)
    cnt = inl.sum(axis=1)
    rms = np.sqrt(np.where(inl, R, 0.0).sum(axis=1) / np.maximum(2 * cnt, 1))
    return np.where(np.isfinite(rms) & (cnt > 0), rms, np.inf)


#: Local optimisation of the winner: refit on its inliers, re-classify, at most this often.
LOCAL_REFITS = 3


def _local_refit(system: LinearSystem, mask: np.ndarray, config) -> np.ndarray:
    """Refit on the inliers and re-classify until the set is stable (LO-RANSAC).

    A hypothesis from 2-10 samples per frame leaves borderline samples on either side;
    the refit on hundreds of inliers is more accurate and sorts them again.
    """
    for _ in range(LOCAL_REFITS):
        if mask.sum() < 3:
            break
        x = solve_system(system, mask, config.gravity)
        new = inlier_mask(system, x, config.ransac.threshold)
        if (
            np.array_equal(new, mask)
            or new.sum() < config.accept.ransac_min_inlier_ratio * mask.size
        ):
            break
        mask = new
    return mask


def _finish(best_mask: np.ndarray, best_score: float, iterations: int, config, system=None):
    if system is not None:
        best_mask = _local_refit(system, best_mask, config)
    M = best_mask.shape[0]
    ratio = float(best_mask.sum()) / M if M else 0.0
    min_ratio = config.accept.ransac_min_inlier_ratio
    fail = checks.gate(
        "lin.ransac_inliers",
        ratio,
        min_ratio,
        lambda: f"RANSAC inlier ratio {100 * ratio:.1f} % < {100 * min_ratio:g} %",
    )
    if fail is not None:
        return fail
    return RansacResult(best_mask, ratio, iterations, float(best_score))


def run_ransac(
    system: LinearSystem,
    samples: Samples,
    config,
    progress: Callable[[int, float], None] | None = None,
) -> RansacResult | Failure:
    """Batched RANSAC: every chunk of hypotheses solved in one numpy computation.

    progress(hypotheses so far, inlier ratio of the best so far) after every chunk (the
    evidence of the inlier check; it may raise to stop the search)."""
    A_w, b_w = _weighted(system)
    M = len(samples)
    Q = config.ransac.iterations
    # drawn chunk by chunk from one generator: the same subsets as draw_subsets(Q) (numpy
    # fills arrays from the stream in order), without drawing those an early stop skips
    rng = np.random.default_rng(config.seed)
    tau = config.ransac.threshold
    by_residual = config.ransac.select == "residual"
    best = None  # (key tuple, mask, score)
    done = 0
    # a first small chunk: clean windows usually stop on their first hypotheses
    chunk = max(1, min(_CHUNK, _CHUNK_PAIRS // max(M, 1)))
    first = min(_FIRST_CHUNK, chunk)
    starts = [0, *range(first, Q, chunk)] if Q > first else [0]
    for q0, q1 in zip(starts, [*starts[1:], Q], strict=True):
        sub = _subsets_from_keys(
            samples.frame, rng.random((q1 - q0, M)), config.ransac.samples_per_frame
        )
        N, r = normal_equations(A_w, b_w, sub)
        X = solve_constrained_batch(N, r, config.gravity)
        res = sample_residuals(system, X)  # [b, M] unweighted
        inl = inlier_mask(system, X, tau, res)
        cnt, mean_res = _scores(res, inl)
        over = np.flatnonzero(cnt > config.ransac.early_stop * M)
        stop = int(over[0]) + 1 if over.size else sub.shape[0]
        cnt, mean_res, inl = cnt[:stop], mean_res[:stop], inl[:stop]
        if by_residual:
            score = _refit_rms(system, A_w, b_w, inl, config.gravity)
            # Alg. 1 literally prefers tiny inlier sets; only those that could pass compete
            score = np.where(cnt >= config.accept.ransac_min_inlier_ratio * M, score, np.inf)
            j = int(np.argmin(score))
            cand = ((score[j],), inl[j], float(score[j]))
        else:
            j = int(np.lexsort((mean_res, -cnt))[0])
            cand = ((-int(cnt[j]), mean_res[j]), inl[j], float(cnt[j]) / M)
        if best is None or cand[0] < best[0]:
            best = cand
        done = q0 + stop
        if progress is not None:
            progress(done, float(np.mean(best[1])) if M else 0.0)
        if over.size:
            break
    return _finish(best[1].copy(), best[2], done, config, system)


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
    return _finish(best_mask.copy(), best_score, done, config, system)
