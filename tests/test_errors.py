"""Every bad input gets a clear error: eagerly, under jit, and from the CLI."""

import json
import math
import os
import subprocess
import sys

import diffrax
import jax
import jax.numpy as jnp
import pytest

import difffun as df
from difffun._cli import main  # the CLI entry point, run in-process (on purpose)

BAD_PARAMS = [
    ({"car_mass": -12_000.0}, "car_mass must be > 0 kg"),
    ({"wire_modulus": 0.0}, "wire_modulus must be > 0 Pa"),
    ({"wire_area": -1e-4}, "wire_area must be > 0 m\\^2"),
    ({"wire_length_2": 0.0}, "wire_length_2 must be > 0 m"),
    ({"passenger_mass": math.nan}, "passenger_mass is NaN"),
    ({"passengers_1": -3.0}, "passengers_1 must be >= 0"),
    ({"slope_angle": 7.0}, "slope_angle must be between"),
    # case B, car 1 climbs 18 m: a 10 m wire is too short
    ({"wire_length_1": 10.0}, "wire_length_1 \\(m\\) is shorter than the travel"),
    # on the flat, car 2's wire has nothing to hold: slack at t = 0
    ({"slope_angle": 0.0}, "wire 2 is slack at t = 0"),
]


def _run(params, v0=3.0):
    return df.plan(params, v0, df.ConstantDeceleration(0.25))


@pytest.mark.parametrize("change,msg", BAD_PARAMS)
def test_bad_parameters_raise_eagerly(change, msg):
    params, v0 = df.paper_case("B", **change)
    with pytest.raises(df.DifffunInputError, match=msg):
        _run(params, v0)


@pytest.mark.parametrize("change,msg", BAD_PARAMS)
def test_bad_parameters_raise_under_jit(change, msg):
    params, v0 = df.paper_case("B", **change)
    with pytest.raises(Exception, match=msg):
        jax.block_until_ready(jax.jit(lambda p: _run(p, v0).car2_position)(params))


def test_one_bad_member_under_vmap_raises_with_its_message():
    params, v0 = df.paper_case("B")
    batch = params.replace(car_mass=jnp.asarray([12_000.0, -1.0]))
    with pytest.raises(Exception, match="car_mass must be > 0 kg"):
        jax.vmap(lambda p: _run(p, v0).car2_position,
                 in_axes=(df.batch_axes(batch, "car_mass"),))(batch)


def test_unknown_parameter_name():
    with pytest.raises(df.DifffunInputError, match="unknown parameter name 'car_mas'.*car_mass"):
        df.paper(car_mas=1.0)


def test_nan_initial_speed():
    params, _ = df.paper_case("C")
    with pytest.raises(df.DifffunInputError, match="initial speed is NaN"):
        _run(params, math.nan)


def test_solver_failure_is_reported_clearly():
    params, v0 = df.paper_case("B")
    with pytest.raises(df.SimulationError, match="max_steps"):
        df.plan(params, v0, df.ConstantDeceleration(0.25),
                options=df.SolverOptions(max_steps=50))
    sol = df.plan(params, v0, df.ConstantDeceleration(0.25),
                  options=df.SolverOptions(max_steps=50), throw=False)
    assert not bool(sol.ok)


def test_failures_are_one_type_results():
    """Solution.result, the SimulationError and the scenario checks' errors all carry
    a df.RESULTS member (diffrax's members plus one per scenario check)."""
    params, v0 = df.paper_case("B")
    starved = df.SolverOptions(max_steps=50)
    sol = df.plan(params, v0, df.ConstantDeceleration(0.25), options=starved,
                  throw=False)
    assert isinstance(sol.result, df.RESULTS)
    assert bool(sol.result == df.RESULTS.max_steps_reached)
    assert bool(sol.result == df.RESULTS.promote(diffrax.RESULTS.max_steps_reached))
    with pytest.raises(df.SimulationError, match="max_steps") as err:
        df.plan(params, v0, df.ConstantDeceleration(0.25), options=starved)
    assert bool(err.value.result == df.RESULTS.max_steps_reached)
    good = _run(params, v0)
    assert bool(good.result == df.RESULTS.successful) and df.RESULTS[good.result] == ""
    bad, _ = df.paper_case("B", slope_angle=0.0)
    with pytest.raises(df.DifffunInputError, match="wire 2 is slack") as err:
        _run(bad, v0)
    assert bool(err.value.result == df.RESULTS.slack_wire_2)
    assert str(err.value) == df.RESULTS[df.RESULTS.slack_wire_2]
    # diffrax's, the 6 checks and friction_events_exhausted (stick-slip)
    assert len(df.RESULTS) == len(diffrax.RESULTS) + 7


def test_bad_law_parameters():
    params, v0 = df.paper_case("C")
    with pytest.raises(df.DifffunInputError, match="deceleration must be > 0"):
        _run(params.replace(), v0) if False else df.plan(params, v0, df.ConstantDeceleration(0.0))


# ---------------------------------------------------------------- TOML and CLI

GOOD = """
case = "C"
[params]
passengers_1 = 100
wire_damping = 10000.0
[initial]
speed = 2.5
[law]
kind = "cycloidal"
duration = 10.0
on = "capstan"
[run]
duration = 20.0
"""


def test_scenario_toml_round_trip(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(GOOD)
    sc = df.load_scenario(path)
    assert float(sc.params.passengers_1) == 100.0
    assert float(sc.params.wire_length_1) == 661.0  # from case C
    assert float(sc.initial_speed) == 2.5
    assert sc.on == "capstan" and sc.duration == 20.0
    assert isinstance(sc.law, df.Cycloidal) and float(sc.law.duration) == 10.0
    assert df.law_to_table(sc.law, sc.on) == {"kind": "cycloidal", "on": "capstan",
                                              "duration": 10.0}


BAD_TOML = [
    ("[params]\ncar_mas = 1.0\n", "unknown parameter name 'car_mas'"),
    ("[params]\ncar_mass = -5.0\n", "car_mass must be > 0 kg"),
    ("[params]\nwire_modulus = nan\n", "wire_modulus is NaN"),
    ("[params]\ncar_mass = \"heavy\"\n", "car_mass must be a number in kg"),
    ("[law]\nkind = \"bang_bang\"\n", "unknown \\[law\\] kind 'bang_bang'"),
    ("[law]\non = \"car3\"\n", "unknown \\[law\\] on"),
    ("[law]\nkind = \"cycloidal\"\nduration = -1\n", "duration must be > 0 s"),
    ("[initial]\nspeed = inf\n", "speed is NaN or infinite"),
    ("[run]\nduraton = 3\n", "unknown key 'duraton' in \\[run\\]"),
    ("this is = = not toml", "not valid TOML"),
]


@pytest.mark.parametrize("text,msg", BAD_TOML)
def test_bad_scenario_files(tmp_path, text, msg):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(df.DifffunInputError, match=msg):
        df.load_scenario(path)


def _cli(argv, capsys):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("text,msg", BAD_TOML[:4])
def test_cli_bad_scenario_exit_2_one_line_nothing_touched(tmp_path, capsys, text, msg):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "summary.json").write_text('{"keep": true}')
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code, _, err = _cli(["simulate", str(path), "--out", str(out_dir)], capsys)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert json.loads((out_dir / "summary.json").read_text()) == {"keep": True}
    assert sorted(os.listdir(out_dir)) == ["summary.json"]


def test_cli_slack_wire_and_short_wire_exit_2(tmp_path, capsys):
    for text, msg in [("case = \"B\"\n[params]\nslope_angle = 0.0\n", "slack"),
                      ("case = \"B\"\n[params]\nwire_length_1 = 10.0\n", "shorter than")]:
        path = tmp_path / "bad.toml"
        path.write_text(text)
        code, _, err = _cli(["simulate", str(path), "--out", str(tmp_path / "o")], capsys)
        assert code == 2 and msg in err and len(err.strip().splitlines()) == 1
        assert not (tmp_path / "o").exists()


def test_cli_usage_errors_exit_2(tmp_path, capsys):
    for argv in (["reproduce", "--cases", "A,Q"], ["simulate", str(tmp_path / "none.toml")],
                 ["frobnicate"], ["reproduce", "--bogus"]):
        code, _, err = _cli(argv, capsys)
        assert code == 2, argv
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, (argv, err)


def test_cli_simulate_writes_summary_csv_and_figure(tmp_path, capsys):
    path = tmp_path / "good.toml"
    path.write_text(GOOD)
    code, out, err = _cli(["simulate", str(path), "--out", str(tmp_path / "o")], capsys)
    assert code == 0, err
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert set(summary["cases"]["good"]) == set(df.METRIC_NAMES)
    assert summary["params"]["passengers_1"] == 100.0
    header = (tmp_path / "o" / "good.csv").read_text().splitlines()[0]
    assert header.split(",") == list(df.COLUMNS)
    assert (tmp_path / "o" / "good.png").stat().st_size > 10_000


def test_cli_as_a_subprocess_has_no_traceback(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[params]\ncar_mass = -1\n")
    proc = subprocess.run([sys.executable, "-m", "difffun", "simulate", str(path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        "difffun: error: car_mass must be > 0 kg; got a value <= 0. Fix the sign or the "
        "unit of car_mass"
    )


def test_cli_prints_difffuns_warnings_as_one_line(tmp_path, capsys, monkeypatch):
    """A DifffunWarning raised during a command is one line on stderr, as an error is
    (no file name, no source line); the command's result and exit code stand, and
    other warnings keep Python's format."""
    import importlib
    import warnings

    cli_main = importlib.import_module("difffun._cli.main")  # internal: the command
    cmd = cli_main._cmd_simulate

    def simulate_and_warn(args):
        warnings.warn("difffun: the compiled program x is not kept", df.DifffunWarning)
        warnings.warn("a result to read with care", df.LawNotFollowedWarning)
        warnings.warn("not difffun's", UserWarning)
        return cmd(args)

    monkeypatch.setattr(cli_main, "_cmd_simulate", simulate_and_warn)
    path = tmp_path / "good.toml"
    path.write_text(GOOD)
    with pytest.warns(UserWarning) as passed_on:  # the handler that was there
        handler = warnings.showwarning
        code, _, err = _cli(["simulate", str(path), "--out", str(tmp_path / "o")],
                            capsys)
        assert warnings.showwarning is handler  # restored after the command
    assert code == 0, err
    assert err.strip().splitlines() == [
        "difffun: warning: the compiled program x is not kept",
        "difffun: warning: a result to read with care"]
    assert [str(w.message) for w in passed_on] == ["not difffun's"]
    assert (tmp_path / "o" / "summary.json").exists()
    # -W error: the warning stops the command, one line, exit 1, nothing written
    with warnings.catch_warnings():
        warnings.simplefilter("error", df.DifffunWarning)
        code, _, err = _cli(["simulate", str(path), "--out", str(tmp_path / "o2")],
                            capsys)
    assert code == 1
    assert err.strip().splitlines() == [
        "difffun: error: the compiled program x is not kept (a warning, made an error "
        "by -W or PYTHONWARNINGS)"]
    assert not (tmp_path / "o2").exists()
