"""The rule of a fix (docs/explain.md, ``verdict.fixes``): a substitution fixes a failure
only if its attempt passes every check AND its gravity error falls below the original's.

Hand-made outcomes (issue 30's room1 numbers: the original fails at 1.27°, ``K = 2000``
passes at 12.22°): the truth here is the stated rule, applied to numbers the verdict did not
make. With the old rule (any pass is a fix) K = 2000 explained the failure.
"""

from __future__ import annotations

from ffinit_core.explain.results import Outcome, Trial
from ffinit_core.explain.verdict import decide, fixes, settled


def _failed(g: float | None) -> Outcome:
    errors = {} if g is None else {"gravity_deg_refined": g}
    return Outcome(False, "nl", "nl.residual", "residual 0.7 px > 0.55 px", 0.7, 0.55, errors)


def _trial(names: tuple[str, ...], label: str, cause: str, g: float | None) -> Trial:
    errors = {} if g is None else {"gravity_deg_refined": g}
    return Trial(names, label, cause, Outcome(True, errors=errors))


K2000 = _trial(("samples",), "K = 2000", "samples", 12.22)
BIASES = _trial(("biases",), "the true biases", "biases", 0.41)


def test_a_pass_with_a_larger_error_is_not_a_fix():
    base = _failed(1.27)
    assert not fixes(base, K2000) and fixes(base, BIASES)
    assert not settled(base, [K2000])  # so the pairs run
    cause, names, text = decide(base, [K2000])
    assert cause == "unexplained" and names == ()
    assert text.endswith(
        "; K = 2000 passes the checks but raises the gravity error 1.27° → 12.22°: not a fix"
    )


def test_the_fix_is_named_and_the_lucky_pass_is_not_in_also():
    cause, names, text = decide(_failed(1.27), [K2000, BIASES])
    assert cause == "biases" and names == ("biases",)
    assert "also:" not in text
    assert "with the true biases the attempt succeeds, gravity 1.27° → 0.41°" in text
    assert "K = 2000 passes the checks but raises the gravity error 1.27° → 12.22°" in text


def test_without_an_error_to_compare_passing_the_checks_decides():
    # the original stopped at a gate before estimating gravity: no error to compare
    assert fixes(_failed(None), K2000)
    assert decide(_failed(None), [K2000])[0] == "samples"
    # no ground truth for the substituted attempt
    assert fixes(_failed(1.27), _trial(("ransac",), "RANSAC on", "ransac", None))
    # a failing substitution never fixes
    failing = Trial(("model",), "the perfect model", "model", _failed(0.1))
    assert not fixes(_failed(1.27), failing)


def test_an_equal_error_is_not_a_fall():
    assert not fixes(_failed(1.27), _trial(("ransac",), "RANSAC off", "ransac", 1.27))
