"""The option table: one row per option, every CLI generated from it, ranges enforced on
every path a value can come by (flag, --set, YAML, panel), old spellings kept."""

from __future__ import annotations

import argparse

import pytest

from app import cli_eval, cli_predict, cli_run, cli_viz
from app.cli_common import DEST
from ffinit_core.errors import ConfigError
from ffinit_core.options import (
    DATASET_PROFILES,
    OPTIONS,
    InitConfig,
    canonical_name,
    read_config_file,
    resolve_config,
)

PARSERS = {
    "ffinit-run": (cli_run.build_parser, ()),
    "ffinit-viz": (cli_viz.build_parser, ()),
    "ffinit-eval": (cli_eval.build_parser, ("method",)),  # --methods instead
    "ffinit-predict": (cli_predict.build_parser, ("method",)),  # runs no method
}


def test_every_option_has_doc_default_and_range():
    for name, spec in OPTIONS.items():
        assert spec.doc and len(spec.doc) > 10, name
        assert spec.check(spec.default) == spec.default, name  # the default is valid
        if spec.kind in (int, float):
            assert spec.lo is not None, f"{name} has no lower bound"
            assert spec.expected().startswith(("an integer", "a number")), name
        if spec.kind is str and name not in ("method", "model"):
            assert spec.choices, f"{name} has no choices"
    # units where the quantity has one (the rest are counts, ratios or weights)
    units = {n: s.unit for n, s in OPTIONS.items()}
    assert units["window"] == "s" and units["min_rotation"] == "deg"
    assert units["max_reproj_residual"] == "px" and units["gravity"] == "m/s^2"


def test_names_are_unique_and_aliases_resolve_to_them():
    assert len(OPTIONS) == len(set(OPTIONS))
    assert canonical_name("window_s") == canonical_name("window") == "window"
    assert canonical_name("grid_n") == "grid" and canonical_name("ransac_thr") == "ransac_threshold"
    assert canonical_name("ransac-threshold") == "ransac_threshold"
    with pytest.raises(ConfigError, match="known option"):
        canonical_name("no_such_option")


def test_every_cli_accepts_exactly_the_table():
    for prog, (build, excluded) in PARSERS.items():
        parser = build()
        dests = {a.dest for a in parser._actions}
        want = {DEST.format(n) for n in OPTIONS if n not in excluded}
        generated = {d for d in dests if d.startswith("opt_")}
        assert generated == want, (prog, generated ^ want)
        for name, spec in OPTIONS.items():
            if name in excluded:
                continue
            action = next(a for a in parser._actions if a.dest == DEST.format(name))
            assert spec.flag in action.option_strings, (prog, name)
        assert {"--set", "--config", "--describe"} <= set(parser._option_string_actions)


def test_old_spellings_still_work_on_the_command_line():
    parser = cli_run.build_parser()
    args = parser.parse_args(["--window", "0.8", "--grid", "2", "--K", "50", "--grid-n", "4"])
    assert args.opt_window == 0.8 and args.opt_K == 50 and args.opt_grid == 4
    args = parser.parse_args(["--window-s", "0.6", "--no-ransac"])
    assert args.opt_window == 0.6 and args.opt_ransac is False


def _one_line_error(capsys, fn, argv) -> str:
    code = fn(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    return err[0]


@pytest.mark.parametrize(
    "argv",
    [
        ["--K", "100000"],
        ["--set", "K=100000"],
        ["--set", "k=100000"],
    ],
)
def test_out_of_range_is_one_line_naming_option_and_range(capsys, argv):
    line = _one_line_error(capsys, cli_run.main, ["--seq", "room1", "--t", "5", *argv])
    assert "K=100000" in line and "[1, 2000]" in line


def test_out_of_range_in_a_yaml_file_names_the_file_and_the_option(capsys, tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("window_s: 0.5\ngrid: 9\n")
    line = _one_line_error(
        capsys, cli_run.main, ["--seq", "room1", "--t", "5", "--config", str(cfg)]
    )
    assert str(cfg) in line and "grid=9" in line and "[1, 5]" in line
    with pytest.raises(ConfigError, match=r"\[1, 5\]"):
        read_config_file(cfg)


def test_eval_and_viz_report_the_same_range(capsys, tmp_path):
    line = _one_line_error(
        capsys, cli_eval.main, ["--seq", "room1", "--out", str(tmp_path / "o"), "--K", "0"]
    )
    assert "K=0" in line and "[1, 2000]" in line
    line = _one_line_error(capsys, cli_viz.main, ["--seq", "room1", "--window", "99"])
    assert "window=99" in line and "[0.1, 10]" in line


@pytest.mark.parametrize("main", [cli_run.main, cli_viz.main], ids=["run", "viz"])
@pytest.mark.parametrize("bad", [["--set", "K=100000"], ["--config", "BAD"]], ids=["set", "file"])
def test_a_bad_value_is_reported_before_the_sequence_loads(
    capsys, tmp_path, monkeypatch, main, bad
):
    """A first load renders the sequence (minutes); a bad value must not wait for it (CI found
    ``--set`` checked only after the load, its error line behind 200 lines of progress)."""
    import ffinit_core.session

    def must_not_load(*_a, **_k):
        raise AssertionError("the sequence was loaded before the options were checked")

    monkeypatch.setattr(ffinit_core.session, "load_sequence", must_not_load)
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("grid: 9\n")
    argv = [a if a != "BAD" else str(cfg) for a in bad]
    at = ["--t", "5"] if main is cli_run.main else []
    line = _one_line_error(capsys, main, ["--seq", "room1", *at, *argv])
    want = ("K=100000", "[1, 2000]") if bad[0] == "--set" else (str(cfg), "grid=9", "[1, 5]")
    assert all(w in line for w in want), line


def test_resolver_layers_defaults_profile_file_overrides(tmp_path):
    euroc = resolve_config("euroc")
    assert euroc.accept.min_rotation_deg == DATASET_PROFILES["euroc"]["min_rotation"] == 5.0
    assert euroc.refine.smoothness_weight == 30.0 and euroc.ransac.threshold == 0.01
    unknown = resolve_config("d455")  # a rig without a profile: the default one
    assert unknown.dataset == "tumvi" and unknown.accept.min_rotation_deg == 10.0
    f = tmp_path / "c.yaml"
    f.write_text("min_rotation_deg: 7.5\nK: 60\n")  # old field names are aliases
    cfg = resolve_config("euroc", f, {"K": 70})
    assert cfg.accept.min_rotation_deg == 7.5 and cfg.sampling.K == 70
    assert cfg.ransac.threshold == 0.01  # the profile still below the file
    again = resolve_config(None, None, cfg.to_dict())
    assert again == cfg  # to_dict / from_dict round trip (dataset included)
    back = tmp_path / "back.yaml"
    back.write_text(cfg.to_yaml())
    assert InitConfig.from_yaml(back) == cfg


def test_replace_checks_and_keeps_the_rest():
    cfg = InitConfig.for_dataset("tumvi")
    other = cfg.replace(grid=2, window_s=0.8)
    assert other.refine.grid_n == 2 and other.window.window_s == 0.8
    assert other.sampling.K == cfg.sampling.K
    with pytest.raises(ConfigError, match=r"keyframes=1: expected an integer in \[2, 30\]"):
        cfg.replace(keyframes=1)
    with pytest.raises(ConfigError, match="true or false"):
        cfg.replace(ransac="maybe")


def test_describe_lists_every_option_with_its_range():
    text = InitConfig.for_dataset("euroc").describe()
    for spec in OPTIONS.values():
        assert spec.flag in text
    assert "[1, 2000]" in text and "sweep" in text


def test_panel_holds_an_out_of_range_value_to_its_range_and_keeps_running():
    import viser

    from app.viser_panel import VizPanel
    from ffinit_core.session import InitializerSession

    try:
        from tests.test_app_fakes import fake_initialize, fake_sequence
    except ImportError:  # pragma: no cover
        from test_app_fakes import fake_initialize, fake_sequence

    session = InitializerSession(
        fake_sequence(), initialize=fake_initialize, make_model=lambda *a: None
    )
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    panel = VizPanel(server, session, overview=False, auto_run=False)
    try:
        # a number field (a text field parsed as a number, issue 30): the panel holds it to the
        # option table's range (issue 15) and says so
        panel.h_ransac_iterations.value = "999999"
        assert panel.wait_idle(20)
        assert panel.h_ransac_iterations.value == "5000"
        assert "[1, 5000]" in panel.h_input_note.content
        panel.request_run()
        assert panel.wait_idle(20)
        out = panel.history.current
        assert out.error is None and out.params["ransac_iterations"] == 5000
        assert out.result.success
    finally:
        panel.close()
        server.stop()


def test_argparse_type_errors_are_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        cli_run.build_parser().parse_args(["--keyframes", "x"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "keyframes" in err[0] and "[2, 30]" in err[0]
    assert isinstance(cli_run.build_parser(), argparse.ArgumentParser)
