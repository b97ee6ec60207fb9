"""The acceptance checks of an attempt: one definition each, recorded with their margins.

Every check guards one failure reason (``obs.low_rotation``, ``lin.residual``, ...) and
compares one measured number with one threshold, the value of an option of the table
(``CheckSpec.option``; the ``accept`` group holds most of them). A stage evaluates a check
with ``gate(name, measured, threshold, message)``: it returns the stage's ``Failure`` when the
check fails, and records the check (passed or failed, with its measured value) in the
``CheckLog`` of the running attempt, if any; called outside an attempt (a test calling a
stage) it only decides. The pipeline opens the log (``recording``) around an attempt, and
``CheckLog.close`` fills in the checks a method declares but never reached.

A method that reports a refusal as a plain ``Failure`` (``AttemptContext.check``) gets it
recorded too (``CheckLog.add_failure``), with the direction of its ``CHECKS`` entry or, for
a reason not listed here, the side its measured value lies on.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from ffinit_core.init.records import Check, Failure


@dataclass(frozen=True)
class CheckSpec:
    """A check: its failure reason, the passing relation measured ``direction`` threshold
    (``>=``, ``>``, ``<=``, ``<``; "" for a check without numbers), the option that sets the
    threshold (None: fixed; ``rank_rtol`` defines the numerical rank compared with the 7
    unknowns; ``window`` less the 1 ms start tolerance), the unit of both numbers and what
    is measured. ``exact``: a check that passes only at its threshold (the full rank), so
    a zero margin is no near miss."""

    name: str
    direction: str
    option: str | None
    unit: str
    doc: str
    exact: bool = False

    @property
    def category(self) -> str:
        return self.name.split(".", 1)[0]

    def passes(self, measured: float, threshold: float) -> bool:
        """measured <direction> threshold (NaN never passes)."""
        m, t = float(measured), float(threshold)
        return bool(
            {
                ">=": m >= t,
                ">": m > t,
                "<=": m <= t,
                "<": m < t,
            }[self.direction]
        )


_SPECS = (
    # the window (every method, init/window.py)
    CheckSpec("obs.window_outside", ">=", "window", "s",
              "time from the first camera frame to t_new (the window length, less 1 ms)"),
    CheckSpec("obs.too_few_frames", ">=", "keyframes", "", "camera frames in the window"),
    CheckSpec("obs.imu_gap", "<=", "max_imu_gap", "s", "largest gap between IMU samples"),
    CheckSpec("obs.low_rotation", ">=", "min_rotation", "deg",
              "integrated gyro rotation over the window"),
    CheckSpec("obs.missing_image", "", None, "", "every keyframe image readable"),
    # the feature-free linear stage (ff, sc)
    CheckSpec("obs.too_few_samples", ">=", "min_samples", "", "samples over all frames"),
    CheckSpec("lin.rank_deficient", ">=", "rank_rtol", "",
              "numerical rank of the weighted linear system (7 unknowns; rank_rtol sets it)",
              exact=True),
    CheckSpec("lin.ill_conditioned", "<=", "max_cond_block", "",
              "condition number of the [s, v] block"),
    CheckSpec("lin.ransac_inliers", ">=", "ransac_min_inliers", "", "RANSAC inlier ratio"),
    CheckSpec("lin.nonfinite", "", None, "", "the linear solution is finite"),
    CheckSpec("lin.residual", "<=", "max_linear_residual", "",
              "mean weighted linear residual over the solve's rows"),
    CheckSpec("lin.gravity_norm", "<=", "gravity_norm_tol", "m/s^2", "| |g| - gravity |"),
    CheckSpec("lin.negative_scale", ">", None, "", "linear scale"),
    # feature tracks (sc, dongsi)
    CheckSpec("obs.too_few_tracks", ">=", "min_tracks", "", "usable feature tracks"),
    # the baselines (baselines/, methods/dongsi, lc, dep_ab, dep_const)
    CheckSpec("obs.no_camera_poses", "", None, "", "the model gives camera poses (LC, depth)"),
    CheckSpec("obs.too_few_poses", ">=", "dongsi_poses", "", "pose times OpenVINS selects"),
    CheckSpec("obs.too_few_measurements", ">=", None, "",
              "observation rows of the closed form against its unknowns (3 per feature + 6)"),
    CheckSpec("lin.alignment", "<=", "lc_gravity_tol", "m/s^2",
              "| |g| - gravity | of LC's free alignment (VINS-Mono's check)"),
    CheckSpec("lin.features_behind", ">=", "baseline_min_features", "",
              "features in front of camera 0"),
    # refinement (every method)
    CheckSpec("nl.bad_start", ">", None, "", "start scale of the refinement (above 1e-5)"),
    CheckSpec("nl.no_samples", ">=", None, "", "inlier samples outside keyframe 0"),
    CheckSpec("nl.solver", "", None, "", "Levenberg-Marquardt ran"),
    CheckSpec("nl.not_converged", "<", "lm_max_iterations", "",
              "Levenberg-Marquardt iterations (converged before the limit)"),
    CheckSpec("nl.residual", "<=", "max_reproj_residual", "px",
              "mean reprojection residual after refinement"),
    CheckSpec("nl.scale_spread", "<=", "max_scale_std", "", "std of the regional scales"),
    # covariance
    CheckSpec("cov.singular", ">", None, "",
              "smallest eigenvalue of the newest state's marginal covariance"),
)  # fmt: skip
#: Every check by name (its failure reason), in pipeline order.
CHECKS: dict[str, CheckSpec] = {s.name: s for s in _SPECS}

#: The window's checks, evaluated for every method before its own (pipeline order).
WINDOW_CHECKS = ("obs.window_outside", "obs.too_few_frames", "obs.imu_gap", "obs.low_rotation")
#: The feature-free linear stage's checks (ff, sc), in order.
LINEAR_CHECKS = (
    "obs.too_few_samples",
    "lin.rank_deficient",
    "lin.ill_conditioned",
    "lin.ransac_inliers",
    "lin.residual",
    "lin.gravity_norm",
    "lin.negative_scale",
)
#: The final checks of every refined method: refinement, then covariance.
REFINED_CHECKS = ("nl.not_converged", "nl.residual", "nl.scale_spread", "cov.singular")


class CheckLog:
    """The checks of one attempt in the order they were evaluated."""

    def __init__(self) -> None:
        self.checks: list[Check] = []

    def add(self, check: Check) -> None:
        self.checks.append(check)

    def add_failure(self, failure: Failure) -> None:
        """The check a ``Failure`` reports, unless ``gate`` recorded it already."""
        last = self.checks[-1] if self.checks else None
        if last is not None and last.status == "fail" and last.name == failure.reason:
            return
        self.add(failed_check(failure))

    def close(self, order: Sequence[str], failed: bool) -> list[Check]:
        """The evaluated checks plus every declared one never evaluated: "not reached" when
        it comes after the last evaluated check in ``order`` and the attempt failed,
        "skipped" otherwise (e.g. the RANSAC check with RANSAC off)."""
        out = list(self.checks)
        seen = {c.name for c in out}
        pos = [order.index(c.name) for c in out if c.name in order]
        last = max(pos) if pos else -1
        for k, name in enumerate(order):
            if name in seen:
                continue
            status = "not reached" if failed and k > last else "skipped"
            spec = CHECKS.get(name)
            out.append(
                Check(
                    name,
                    status,
                    direction=spec.direction if spec else "",
                    option=spec.option if spec else None,
                    unit=spec.unit if spec else "",
                )
            )
        return out


_LOG: contextvars.ContextVar[CheckLog | None] = contextvars.ContextVar(
    "ffinit_checks", default=None
)


@contextlib.contextmanager
def recording(log: CheckLog) -> Iterator[CheckLog]:
    """Record the checks evaluated in this thread into ``log`` (the pipeline, per attempt)."""
    token = _LOG.set(log)
    try:
        yield log
    finally:
        _LOG.reset(token)


#: gate's default for ``option``: the check's own (CheckSpec.option).
FROM_SPEC = object()


def _number(v: float | None) -> float | None:
    return None if v is None else float(v)


def gate(
    name: str,
    measured: float | None,
    threshold: float | None,
    message: str | Callable[[], str],
    *,
    passed: bool | None = None,
    note: str = "",
    option: str | None | object = FROM_SPEC,
) -> Failure | None:
    """Evaluate check ``name``: the Failure (category from the name, the message, measured
    and threshold) when it fails, else None; recorded in the running attempt's log.

    passed: the verdict when the stage decides it itself (a check without numbers, or a
    flag such as ``converged``); otherwise ``measured <direction> threshold``, and a missing
    or NaN measured value fails. option: the option that sets this threshold when it is not
    the check's usual one (a baseline's own option; None: a derived threshold).
    """
    spec = CHECKS[name]
    if passed is None:
        ok = (
            measured is not None
            and threshold is not None
            and np.isfinite(measured)
            and spec.passes(measured, threshold)
        )
    else:
        ok = bool(passed)
    log = _LOG.get()
    if log is not None:
        log.add(
            Check(
                name,
                "pass" if ok else "fail",
                _number(measured),
                _number(threshold),
                spec.direction,
                spec.option if option is FROM_SPEC else option,
                spec.unit,
                note,
            )
        )
    if ok:
        return None
    text = message() if callable(message) else message
    return Failure(spec.category, name, text, _number(measured), _number(threshold))


def failed_check(failure: Failure) -> Check:
    """The failed check a Failure reports: direction from CHECKS, or (a reason not listed)
    the relation its measured value breaks."""
    spec = CHECKS.get(failure.reason)
    direction, option, unit = "", None, ""
    if spec is not None:
        direction, option, unit = spec.direction, spec.option, spec.unit
    elif failure.measured is not None and failure.threshold is not None:
        direction = ">=" if failure.measured < failure.threshold else "<="
    return Check(
        failure.reason,
        "fail",
        _number(failure.measured),
        _number(failure.threshold),
        direction,
        option,
        unit,
    )


def record_failure(failure: Failure) -> None:
    """Record a Failure's check in the running attempt's log (no-op outside an attempt)."""
    log = _LOG.get()
    if log is not None:
        log.add_failure(failure)
