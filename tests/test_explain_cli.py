"""ffinit-run --explain and ffinit-eval --explain on windows refused by the rotation gate:
the cause (too little motion) is known by construction, and a window twice as long is
checked, from the IMU alone, to rotate enough."""

from __future__ import annotations

import csv
import json

import numpy as np

from ffinit_core import imu as imu_mod
from ffinit_core.session import load_sequence
from ffinit_core.types import NS_PER_S


def _low_rotation_time(seq, threshold: float = 10.0) -> float:
    """--t of a room1 window rotating less than the threshold over 0.5 s and clearly more
    over 1 s (from the gyro: what the gate measures)."""
    t = seq.frames.t_ns
    for tn in t[t >= t[0] + NS_PER_S]:
        r05 = imu_mod.rotation_angle_deg(seq.imu, int(tn - NS_PER_S // 2), int(tn))
        r10 = imu_mod.rotation_angle_deg(seq.imu, int(tn - NS_PER_S), int(tn))
        if r05 < threshold - 1.0 and r10 > threshold + 3.0:
            return float((tn - t[0]) / NS_PER_S)
    raise AssertionError("room1 has no such window")


def test_run_explain_json_and_table(capsys):
    from app.cli_run import main

    t = _low_rotation_time(load_sequence("room1"))
    rc = main(["--seq", "room1", "--t", f"{t:.3f}", "--explain", "--json"])
    out = capsys.readouterr().out.strip().splitlines()
    assert rc == 1 and len(out) == 1
    e = json.loads(out[0])["explanation"]
    assert e["original"]["reason"] == "obs.low_rotation"
    assert e["original"]["measured"] < e["original"]["threshold"] == 10.0
    assert e["cause"] == "motion" and e["explained_by"] == ["window"]
    window = next(x for x in e["trials"] if x["names"] == ["window"])
    assert window["outcome"]["success"] and window["outcome"]["errors"]["gravity_deg_refined"]
    assert main(["--seq", "room1", "--t", f"{t:.3f}", "--explain"]) == 1
    text = capsys.readouterr().out
    assert "why?" in text and "verdict: explained by the motion" in text
    assert "a 1 s window" in text


def test_eval_explain_writes_causes(tmp_path, sim_dir):
    """A rotation threshold no 0.5 s window of the sequence reaches but some 1 s windows do:
    every failed attempt is the gate's, and each one whose newest frame has 1 s of data
    before it is explained by the motion."""
    from app.cli_eval import main

    root = sim_dir(scene="room", duration_s=3.0, imu_noise=False, bias=False, seed=2)
    seq = load_sequence(str(root))
    t = seq.frames.t_ns
    r05 = [imu_mod.rotation_angle_deg(seq.imu, int(x - NS_PER_S // 2), int(x)) for x in t[10:]]
    threshold = float(np.max(r05)) + 0.5
    out = tmp_path / "ev"
    argv = ["--seq", str(root), "--methods", "ff", "--model", "perfect", "--out", str(out),
            "--no-progress", "--explain", "--explain-limit", "4",
            "--min-rotation", f"{threshold:.3f}"]  # fmt: skip
    assert main(argv) == 0
    with open(out / "attempts.csv") as fh:
        failed = [r for r in csv.DictReader(fh) if r["success"] != "1"]
    assert failed and all(r["reason"] == "obs.low_rotation" for r in failed)
    rows = [json.loads(x) for x in (out / "explanations.jsonl").read_text().splitlines()]
    assert len(rows) == min(4, len(failed))
    expected = []
    for r in rows:
        assert r["original"]["reason"] == "obs.low_rotation"
        tn = int(r["t_new_ns"])
        # the longer window the explanation tries: 1 s, else 0.75 s, where it fits
        longer = [L for L in (NS_PER_S, 3 * NS_PER_S // 4) if tn - L >= int(t[0])][:1]
        rot = [imu_mod.rotation_angle_deg(seq.imu, tn - L, tn) for L in longer]
        enough = bool(rot) and rot[0] > threshold
        expected.append(enough)
        # everything else is ideal (perfect model, clean IMU): motion, or nothing explains it
        assert r["cause"] == ("motion" if enough else "unexplained"), r["verdict"]
    assert any(expected) and not all(expected)
    causes = (out / "causes.md").read_text()
    assert "Failures by cause" in causes or "by cause" in causes
    assert "| Ours (FF) | " in causes
    assert (out / "figures" / "failure_causes.png").stat().st_size > 1000
    assert "Failure causes" in (out / "summary.md").read_text()
    # resuming explains nothing again
    before = (out / "explanations.jsonl").read_text()
    assert main(argv) == 0
    assert (out / "explanations.jsonl").read_text() == before


def test_panel_view_of_an_explanation():
    """The panel's "why?": the table rows (gravity, velocity and scale with their changes,
    whether a substitution fixes the failure), the title naming the attempt it explains, the
    stale state, the tooltip, of a window the rotation gate refuses (room1), and a bad option
    shown as the outcome's error."""
    from app.explain_view import WhyLabel, run_explain, table_html, table_rows, tooltip
    from ffinit_core.session import InitializerSession

    seq = load_sequence("room1")
    session = InitializerSession(seq)
    t = _low_rotation_time(seq)
    index = int(np.searchsorted(session.attempt_times(), seq.t0_ns + int(t * NS_PER_S) - 1))
    seen: list[str] = []
    out = run_explain(session, index, {}, observers_for=lambda label: seen.append(label) or ())
    e = out.explanation
    assert out.error is None and e.cause == "motion"
    rows = table_rows(e)
    assert len(rows) == 1 + len(e.trials) + len(e.not_possible)
    assert rows[0]["attempt"] == "original" and rows[0]["outcome"] == "obs.low_rotation"
    assert rows[0]["measured"] < rows[0]["threshold"]
    longer = next(r for r in rows if r["attempt"] == "a 1 s window")
    assert longer["outcome"] == "success" and longer["gravity_deg"] > 0
    # the refused original estimated nothing: no change to show, passing the checks decides
    assert longer["change_deg"] is None and longer["fix"] is True
    assert longer["scale_pct"] is not None and longer["velocity_mps"] is not None
    trial = e.trial("window")
    assert longer["scale_pct"] == trial.outcome.errors["scale_pct_refined"]
    assert tooltip(e).endswith(e.verdict) and "motion" in tooltip(e)
    label = WhyLabel(7, index, t)
    page = table_html(e, label)
    assert 'data-cause="motion"' in page and page.count("<tr>") == len(rows) + 1
    assert f'data-attempt="7" data-window="{index}"' in page and 'data-stale="0"' in page
    assert f"why? · attempt 7 · window {index} · t = {t:.2f} s" in page
    stale = table_html(e, label, stale="the panel now shows attempt 8")
    assert 'data-stale="1"' in stale and "opacity" in stale and "attempt 8" in stale
    assert seen[0] == "original" and len(set(seen)) == len(seen)
    bad = run_explain(session, index, {"K": -3})
    assert bad.explanation is None and "K" in bad.error
