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
    sample_blocks,
    sample_depths,
    sample_residuals,
    solve_constrained,
    solve_constrained_batch,
    solve_constrained_normal,
    subset_normal_equations,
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


def _scores(res: np.ndarray, inl: np.ndarray):
    """(inlier count, mean inlier residual) per hypothesis from residuals [B, M]."""
    cnt = inl.sum(axis=1)
    mean_res = np.where(cnt > 0, np.where(inl, res, 0.0).sum(axis=1) / np.maximum(cnt, 1), np.inf)
    return cnt, mean_res


def _refit_rms(system, A_w, b_w, blocks, inl: np.ndarray, gravity: float) -> np.ndarray:
    """RMS weighted row residual over each hypothesis' inliers after refitting on them."""
    N, r = subset_normal_equations(blocks, inl)
    X = solve_constrained_batch(N, r, gravity)
    R = (X @ A_w.T - b_w[None]) ** 2  # [B, 2M]
    R = R.reshape(R.shape[0], -1, 2).sum(axis=2)
    cnt = inl.sum(axis=1)
    rms = np.sqrt(np.where(inl, R, 0.0).sum(axis=1) / np.maximum(2 * cnt, 1))
    return np.where(np.isfinite(rms) & (cnt > 0), rms, np.inf)


#: Local optimisation of the winner: refit on its inliers, re-classify, at most this often.
LOCAL_REFITS = 3


def _local_refit(
    system: LinearSystem, mask: np.ndarray, config, blocks=None, lam: float | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Refit on the inliers and re-classify until the set is stable (LO-RANSAC).

    A hypothesis from 2-10 samples per frame leaves borderline samples on either side;
    the refit on hundreds of inliers is more accurate and sorts them again. A refit is the
    constrained solve of the inliers' normal equations, a masked sum of the per-sample
    blocks (``sample_blocks``: built once, shared with the hypotheses). Its Newton starts
    at the multiplier λ of the system before (lam: the hypothesis') instead of solving the
    6x6 eigenproblem: 3-5 cheap steps instead of an eigenproblem and one step.
    Returns the mask and the refit on exactly that mask (None when the last refit was on
    another one, or there was none).
    """
    if blocks is None:
        blocks = sample_blocks(*_weighted(system))
    x = None
    for _ in range(LOCAL_REFITS):
        if mask.sum() < 3:
            break
        N, r = subset_normal_equations(blocks, mask)
        x, lam = solve_constrained_normal(N, r, config.gravity, lam, return_lam=True)
        new = inlier_mask(system, x, config.ransac.threshold)
        if not (new != mask).any() or new.sum() < config.accept.ransac_min_inlier_ratio * mask.size:
            return mask, x
        mask, x = new, None
    return mask, x


def _finish(
    best_mask: np.ndarray,
    best_score: float,
    iterations: int,
    config,
    system=None,
    blocks=None,
    lam: float | None = None,
):
    x = None
    if system is not None:
        best_mask, x = _local_refit(system, best_mask, config, blocks, lam)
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
    return RansacResult(best_mask, ratio, iterations, float(best_score), x)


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
    blocks = sample_blocks(A_w, b_w)  # every hypothesis and refit sums these
    groups = frame_groups(samples.frame)
    M = len(samples)
    Q = config.ransac.iterations
    # drawn chunk by chunk from one generator: the same subsets as draw_subsets(Q) (numpy
    # fills arrays from the stream in order), without drawing those an early stop skips
    rng = np.random.default_rng(config.seed)
    tau = config.ransac.threshold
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
        N, r = subset_normal_equations(blocks, sub)
        X, lam = solve_constrained_batch(N, r, config.gravity, return_lam=True)
        res = sample_residuals(system, X)  # [b, M] unweighted
        inl = inlier_mask(system, X, tau, res)
        cnt, mean_res = _scores(res, inl)
        over = np.flatnonzero(cnt > config.ransac.early_stop * M)
        stop = int(over[0]) + 1 if over.size else sub.shape[0]
        cnt, mean_res, inl = cnt[:stop], mean_res[:stop], inl[:stop]
        if by_residual:
            score = _refit_rms(system, A_w, b_w, blocks, inl, config.gravity)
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
    return _finish(best[1].copy(), best[2], done, config, system, blocks, best[3])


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
