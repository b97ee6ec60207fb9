"""Cache round trip: ``ffinit-predict`` then ``ffinit-run --cache`` reproduce running the model.

The emulator's ``vggt`` profile stands in for a real model run elsewhere: its predictions
are stored under the plain name ``vggt``, so ``ffinit-run --model vggt --cache DIR`` replays
them without any model (replay only: a missing entry is an error, never a recomputation).
"""

from __future__ import annotations

import json
import warnings

import pytest

from app import cli_predict, cli_run
from ffinit_core.models.cache import CacheWarning, list_cache

T_LIST = "1.5,2.0,2.5"


def _assert_same(a, b, where="result"):
    """Equal structure and values; floats to 1e-9 relative. The cached point maps are bit
    for bit the emulator's, but the emulator's own recorded true scale varies by ~1e-13
    between calls (threaded reductions), which reaches the scored errors."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert a == pytest.approx(b, rel=1e-9, abs=1e-12), where
    else:
        assert a == b, where


def _run_json(capsys, *argv: str) -> dict:
    capsys.readouterr()
    code = cli_run.main([*argv, "--json"])
    out = capsys.readouterr().out
    assert code in (0, 1), out  # 1: the attempt failed (still one JSON object)
    res = json.loads(out)
    res.pop("timing_ms")
    return res


@pytest.fixture(scope="module")
def seq_path(sim_dir):
    return str(sim_dir(duration_s=3.0))


def test_predict_then_run_from_cache_reproduces_the_model(seq_path, tmp_path, capsys):
    cache = tmp_path / "cache"
    argv = ["--seq", seq_path, "--model", "emulator:vggt", "--cache-name", "vggt"]
    argv += ["--out", str(cache), "--t-list", T_LIST, "--quiet"]
    assert cli_predict.main(argv) == 0
    first = capsys.readouterr().out
    entries = list_cache(cache)
    assert all(e.ok for e in entries) and len(entries) >= 1
    assert f"{len(entries)} computed" in first
    # resumable: a second run computes nothing
    assert cli_predict.main(argv) == 0
    assert f"0 computed, {len(entries)} already cached" in capsys.readouterr().out

    solved = 0
    for t in T_LIST.split(","):
        direct = _run_json(capsys, "--seq", seq_path, "--t", t, "--model", "vggt")
        replay = _run_json(
            capsys, "--seq", seq_path, "--t", t, "--model", "vggt", "--cache", str(cache)
        )
        # the label says where the prediction came from; every number is the same, bit for bit
        assert (replay.pop("model"), direct.pop("model")) == ("vggt", "emulator:vggt")
        _assert_same(replay, direct)
        solved += direct["linear"] is not None
    assert solved >= 1  # the comparison covers real estimates, not only refusals

    # a window that was not predicted fails clearly (naming the folder), nothing recomputed
    before = len(list_cache(cache))
    capsys.readouterr()
    args = ["--seq", seq_path, "--t", "1.0", "--model", "vggt", "--cache", str(cache), "--json"]
    code = cli_run.main(args)
    out = json.loads(capsys.readouterr().out)
    assert code == 1 and out["failure"]["reason"] == "error.DataError"
    assert str(cache) in out["failure"]["message"] and "ffinit-predict" in out["failure"]["message"]
    assert len(list_cache(cache)) == before


def test_predict_redoes_a_corrupt_entry(seq_path, tmp_path, capsys):
    cache = tmp_path / "cache"
    argv = ["--seq", seq_path, "--model", "emulator:vggt", "--out", str(cache)]
    argv += ["--t-list", "2.0", "--quiet"]
    assert cli_predict.main(argv) == 0
    (entry,) = list_cache(cache)
    entry.path.write_bytes(entry.path.read_bytes()[:100])
    capsys.readouterr()
    with pytest.warns(CacheWarning, match=entry.path.name):
        assert cli_predict.main(argv) == 0
    assert "1 computed" in capsys.readouterr().out
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert all(e.ok for e in list_cache(cache))
    capsys.readouterr()
    assert cli_predict.main(["--check", str(cache)]) == 0
    assert "all entries valid" in capsys.readouterr().out
    entry.path.write_bytes(b"junk")
    assert cli_predict.main(["--check", str(cache)]) == 1
    assert "1 bad entries" in capsys.readouterr().out


def test_predict_bad_arguments_exit_2(seq_path, tmp_path, capsys):
    for bad in (
        ["--t-list", "99"],
        ["--t-list", "x"],
        ["--keyframes", "1"],
        ["--model", "dust3r"],
        ["--out"],  # a missing value: argparse's own one-line error
    ):
        argv = ["--seq", seq_path, "--model", "emulator:vggt", "--out", str(tmp_path / "c")]
        argv.append("--quiet")
        capsys.readouterr()
        assert cli_predict.main(argv + bad) == 2, bad
        err = capsys.readouterr().err
        assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
