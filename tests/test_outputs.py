"""Outputs: nothing is lost or half-written by a failed run (issue 12, C.2), and a car
that has not stopped reports no stop metrics (C.1)."""

import json
import os
import stat
import sys

import numpy as np
import pytest

import difffun as df
from difffun import _io  # the writer is an internal on purpose: its failure paths
from difffun._cli import main  # the CLI entry point, run in-process (on purpose)

SCENARIO = """
case = "C"
[law]
kind = "cycloidal"
duration = 6.0
[run]
duration = 8.0
"""


def _snapshot(folder):
    out = {}
    for root, _, files in os.walk(folder):
        for f in files:
            p = os.path.join(root, f)
            with open(p, "rb") as fh:
                out[os.path.relpath(p, folder)] = (fh.read(), os.stat(p).st_mtime_ns)
    return out


@pytest.fixture()
def earlier_results(tmp_path, capsys):
    """A results folder from an earlier successful run."""
    sc = tmp_path / "s.toml"
    sc.write_text(SCENARIO)
    out = tmp_path / "R"
    assert main(["simulate", str(sc), "--out", str(out)]) == 0
    (out / "afile").write_text("not a folder\n")
    capsys.readouterr()
    return sc, out


def test_failed_log_path_leaves_earlier_results_untouched(earlier_results, capsys):
    """The issue's command: --log under a path component that is a file."""
    sc, out = earlier_results
    before = _snapshot(out)
    rc = main(["simulate", str(sc), "--out", str(out), "--log",
               str(out / "afile" / "log.csv")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and "--log" in err[0] and "afile" in err[0], err
    assert "is a file, not a folder" in err[0]
    assert _snapshot(out) == before  # same bytes and same modification times


def test_failure_while_rendering_replaces_nothing(earlier_results, monkeypatch):
    """A figure that fails to draw after the CSV and JSON were rendered: no file of
    the set replaces its earlier version, and no temporary file is left behind."""
    sc, out = earlier_results
    before = _snapshot(out)

    def broken(*a, **k):
        raise RuntimeError("figure failed")

    # the CLI's own module, on purpose: its figure step made to fail
    monkeypatch.setattr(sys.modules["difffun._cli.main"], "plot_solution", broken)
    rc = main(["simulate", str(sc), "--out", str(out)])
    assert rc == 1  # an internal error, not bad input: one line, exit 1
    assert _snapshot(out) == before
    assert not [f for f in os.listdir(out) if f.startswith(".tmp-")]


def test_output_set_creates_no_folder_when_it_fails(tmp_path):
    target = tmp_path / "new" / "deeper"
    outputs = _io.OutputSet()
    outputs.text(target / "a.txt", "a")

    def fail(tmp):
        raise OSError("disk full")

    outputs.add(target / "b.txt", fail)
    with pytest.raises(OSError, match="disk full"):
        outputs.write()
    assert not (tmp_path / "new").exists()


def test_output_set_refuses_a_folder_as_a_file_and_a_path_written_twice(tmp_path):
    (tmp_path / "d").mkdir()
    with pytest.raises(df.DifffunInputError, match="is a folder"):
        _io.OutputSet().text(tmp_path / "d", "x", "--out").write()
    twice = _io.OutputSet().text(tmp_path / "a", "x").text(tmp_path / "a", "y")
    with pytest.raises(df.DifffunInputError, match="written twice"):
        twice.write()
    assert not (tmp_path / "a").exists()


def test_files_respect_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        _io.write_text(tmp_path / "f.txt", "x")
    finally:
        os.umask(old)
    mode = stat.S_IMODE(os.stat(tmp_path / "f.txt").st_mode)
    assert mode == 0o644  # not mkstemp's 0600


# ---- C.1: a car that never stops within the run


def test_a_law_that_never_stops_reports_no_stop_metrics():
    """0.001 m/s^2 from 3 m/s ends after 3000 s: at 24 s the cars still move at
    2.98 m/s; the old code reported car1_stop_distance = 71.7 and residual 0."""
    p, v0 = df.paper_case("C")
    sol = df.plan(p, v0, df.ConstantDeceleration(0.001))
    m = sol.metrics()
    assert not bool(sol.car1_stopped) and not bool(sol.car2_stopped)
    for k in df.objectives.STOP_METRICS:
        assert np.isnan(m[k]), k
    assert abs(float(sol.car1_speed[-1])) > 2.9  # it really still moves
    # the other metrics are still reported
    assert np.isfinite(m["car2_peak_acceleration"])


def test_a_law_that_stops_reports_its_stop():
    p, v0 = df.paper_case("C")
    sol = df.plan(p, v0, df.ConstantDeceleration(0.25))
    m = sol.metrics()
    assert bool(sol.car1_stopped) and bool(sol.car2_stopped)
    assert m["car1_stop_distance"] == pytest.approx(18.0, abs=1e-6)  # v0²/(2a)


def test_a_car_still_moving_after_its_law_ended_is_not_stopped():
    """The law ends inside the run, but the run ends 0.5 s later while the car is
    still ringing faster than STOP_SPEED: no stop metrics either."""
    p, v0 = df.paper_case("A")
    sol = df.plan(p, v0, df.ConstantDeceleration(0.25), duration=12.3)
    assert float(sol.end_time) <= float(sol.t[-1])
    assert abs(float(sol.car2_speed[-1])) > df.objectives.STOP_SPEED
    assert not bool(sol.car2_stopped)
    assert np.isnan(sol.metrics()["car2_stop_distance"])
    assert bool(sol.car1_stopped)  # car 1 follows the law: at rest


def test_sweep_reports_nan_stop_metrics_for_unstopped_points():
    p, v0 = df.paper_case("C")
    base = df.Scenario(p, v0, df.ConstantDeceleration(0.25), on="capstan")
    # Only the metrics asserted on (a smaller program to compile than all 13).
    table = df.sweep(base, df.grid(**{"law.deceleration": np.array([0.001, 0.25])}),
                     metrics=("car1_stop_distance", "car2_residual_amplitude"))
    c = table.columns
    assert np.isnan(c["car1_stop_distance"][0]) and np.isnan(
        c["car2_residual_amplitude"][0])
    assert c["car1_stop_distance"][1] == pytest.approx(18.0, abs=0.1)
    assert bool(c["ok"][0])  # the solve succeeded; only the stop is undefined


def test_cli_flags_a_car_that_never_stopped(tmp_path, capsys):
    sc = tmp_path / "s.toml"
    sc.write_text('case = "C"\n[law]\nkind = "constant_deceleration"\n'
                  'deceleration = 0.001\non = "car1"\n')
    assert main(["simulate", str(sc), "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert "not stopped" in err and "lengthen [run] duration" in err
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["stopped"]["s"] == {"car1": False, "car2": False}
    assert summary["units"]["metrics"]["car1_stop_distance"] == "m"
    assert summary["units"]["params"]["wire_modulus"] == "Pa"
    assert summary["cases"]["s"]["car1_stop_distance"] is None  # null, not 71.7
    assert summary["cases"]["s"]["car1_residual_amplitude"] is None


def test_unexpected_errors_are_one_line_exit_1_and_debug_shows_them(
        earlier_results, monkeypatch, capsys):
    sc, out = earlier_results

    def broken(*a, **k):
        raise ValueError("boom inside")

    # the CLI's own module, on purpose: its figure step made to fail
    monkeypatch.setattr(sys.modules["difffun._cli.main"], "plot_solution", broken)
    assert main(["simulate", str(sc), "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "internal error: ValueError: boom inside" in err[0]
    with pytest.raises(ValueError, match="boom inside"):
        main(["--debug", "simulate", str(sc), "--out", str(out)])


def test_cli_version_quiet_and_defaults_in_help(earlier_results, capsys):
    sc, out = earlier_results
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == (
        f"difffun {df.__version__}")
    assert main(["-q", "simulate", str(sc), "--out", str(out)]) == 0
    assert capsys.readouterr().out == ""
    for cmd in ("reproduce", "simulate", "identify", "tune", "sweep", "drive", "crane"):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        text = capsys.readouterr().out
        assert "default:" in text, cmd


@pytest.mark.parametrize("ext,magic", [("png", b"\x89PNG"), ("svg", b"<?xml"),
                                       ("pdf", b"%PDF")])
def test_figures_return_the_figure_and_follow_the_extension(tmp_path, ext, magic):
    from difffun import plotting

    p, v0 = df.paper_case("C")
    sol = df.plan(p, v0, df.ConstantDeceleration(0.25), duration=14.0, dt_save=0.1)
    fig = plotting.plot_solution(sol, tmp_path / f"a.{ext}")
    assert len(fig.axes) == 6
    assert (tmp_path / f"a.{ext}").read_bytes().startswith(magic)
    assert plotting.plot_solution(sol) is not None  # no path: only the Figure
