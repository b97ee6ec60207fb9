"""Why did an attempt fail? Counterfactual attribution by substituting one ingredient.

An attempt is re-run on the same window (``InitializerSession.attempt``: the same option
table, the same method registry, the same prediction memo) with one ingredient replaced by
its ideal, and with a few pairs of them when no single one is enough:

==========  ===========  =====================================================================
name        cause        the substitution
==========  ===========  =====================================================================
model       model        simulated data: the ``perfect`` emulator on the same keyframes; real
                         data with ground truth: the model's depths with the true relative poses
biases      biases       the preintegration linearized at the true biases (``bias = truth``)
noise       noise        the spec's IMU regenerated without white noise (same motion, biases)
samples     samples      the most samples the option table allows (``K = 2000``)
ransac      ransac       RANSAC switched on (off) where it was off (on)
ransac_it   ransac       5x the RANSAC iterations
window      motion       a longer window, same newest frame (2 L, else 1.5 L)
keyframes   motion       twice the keyframes
==========  ===========  =====================================================================

A substitution fixes a failure only if its attempt passes every check and its gravity error
falls below the original's (``verdict.fixes``; a pass with a larger error is named as "not a
fix"); where either error is unknown, passing the checks decides.

The verdict names the smallest set of substitutions that turns the failure into a success:
singles first, then pairs. When several singles succeed, the one that leaves the smallest
gravity error explains the most (a success far from the truth is a lucky one); errors within
``verdict.TIE_DEG`` (0.01 deg) of the smallest are a tie, and so is every success without
truth: then the one a user can act on (an option: samples, RANSAC, the window) comes before
an ideal no real run has (a perfect model, true biases, a noise-free IMU). The others are
listed. On a
success the verdict names the single (else pair) that removes most (>= half) of the gravity
error. Pairs run only when no single answers. A substitution the data do not allow (no
ground truth, no spec, a method that samples no point maps) is listed with the reason and
the others still run.

The attempts are independent but for the pairs, which depend on the singles' outcomes. They
take one path (``trials.run_trials``) whoever runs them: with ``jobs`` = 1 (the default, as
starting the pool costs more than it saves for a one-off explanation, measured in
docs/explain.md) the pool of one, this process's session (``trials.LocalRunner``); with
``jobs`` > 1 (None: the cores) the original and the singles at once in the worker processes
of a ``session_pool.SessionPool``, then the pairs (``parallel.PoolRunner``). The explanation
is the same either way, times aside.

The package, along its seams: ``results`` (the plain results), ``substitutions`` (what each
one changes, the pairs), ``ideal`` (the true-poses model, the noise-free IMU), ``trials``
(the one trial path, the pool of one), ``parallel`` (the worker processes), ``verdict``
(the rule above), ``attempt`` (``explain_attempt``).

Nothing here imports a UI; the result (``Explanation``) is plain data (``to_dict``). The
failing check is read from ``InitResult.failure`` (category, reason, measured, threshold);
every check of the attempt (``InitResult.checks``, ``Check.to_dict``) goes to
``Outcome.checks``.
"""

from __future__ import annotations

from ffinit_core.explain.attempt import explain_attempt
from ffinit_core.explain.ideal import TruePosesModel, noise_free_sequence, true_relative_poses
from ffinit_core.explain.parallel import PoolRunner, run_chain, run_recorded
from ffinit_core.explain.results import (
    Explanation,
    Outcome,
    SubstitutionNotPossible,
    Trial,
    explanation_from_dict,
)
from ffinit_core.explain.substitutions import (
    SUBSTITUTIONS,
    Change,
    choose_pairs,
    prepare_change,
)
from ffinit_core.explain.trials import (
    LocalRunner,
    TrialReply,
    TrialTask,
    run_change,
    run_trial,
    run_trials,
)
from ffinit_core.explain.verdict import CAUSE_TEXT, decide

__all__ = [
    "CAUSE_TEXT",
    "SUBSTITUTIONS",
    "Change",
    "Explanation",
    "LocalRunner",
    "Outcome",
    "PoolRunner",
    "SubstitutionNotPossible",
    "Trial",
    "TrialReply",
    "TrialTask",
    "TruePosesModel",
    "choose_pairs",
    "decide",
    "explain_attempt",
    "explanation_from_dict",
    "noise_free_sequence",
    "prepare_change",
    "run_chain",
    "run_change",
    "run_recorded",
    "run_trial",
    "run_trials",
    "true_relative_poses",
]
