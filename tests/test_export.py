"""``difffun export``: the capstan set-point table in every format, read back and
replayed through ``simulate`` to within 1e-6 m of the law (issue 13.5)."""

import json
import re

import numpy as np

import difffun as df
from difffun._cli import main  # the CLI entry point, run in-process (on purpose)

CAPSTAN = """case = "C"
[law]
kind = "polynomial_4567"
duration = 10.0
on = "capstan"
[run]
duration = 12.0
"""
PLANNER = CAPSTAN.replace('on = "capstan"', 'on = "car1"')


def _read(path, fmt):
    text = path.read_text()
    cols = ("t", "capstan_angle", "capstan_speed", "capstan_acceleration")
    if fmt == "csv":
        data = np.loadtxt(path, delimiter=",", skiprows=1)
        assert text.splitlines()[0] == ",".join(cols)
        return {c: data[:, i] for i, c in enumerate(cols)}
    if fmt == "json":
        doc = json.loads(text)
        assert doc["units"]["capstan_angle"] == "rad"
        return {c: np.asarray(doc["columns"][c]) for c in cols}
    if fmt == "c":
        pattern = r"static const double {}\[DIFFFUN_SETPOINTS\] = \{{(.*?)\}};"
        n = int(re.search(r"#define DIFFFUN_SETPOINTS (\d+)", text).group(1))
    else:
        pattern = r"{} : ARRAY\[0\.\.\d+\] OF LREAL := \[(.*?)\];"
        n = None
    out = {}
    for c in cols:
        body = re.search(pattern.format(c), text, flags=re.S).group(1)
        out[c] = np.array([float(x) for x in body.replace("\n", " ").split(",")])
        assert n is None or out[c].size == n
    return out


def test_export_round_trip_replays_the_law(tmp_path):
    """Every format read back gives the same table; replayed through simulate it
    follows the law to within 1e-6 m between the cycles too."""
    sc_path = tmp_path / "law.toml"
    sc_path.write_text(CAPSTAN)
    tables = {}
    for fmt in ("csv", "json", "c", "st"):
        out = tmp_path / f"sp.{fmt}"
        assert main(["-q", "export", str(sc_path), "--cycle", "0.01", "--format", fmt,
                     "--out", str(out)]) == 0
        tables[fmt] = _read(out, fmt)
    table = tables["csv"]
    for fmt, other in tables.items():  # 17 digits everywhere: the same numbers
        for c, v in other.items():
            np.testing.assert_array_equal(v, table[c], err_msg=f"{fmt} {c}")
    sc = df.load_scenario(sc_path)
    R = float(sc.params.capstan_radius)
    t = table["t"]
    assert t.size == 1201 and np.allclose(np.diff(t), 0.01, atol=1e-12)
    # the table is the law, sample by sample
    k = sc.law.kinematics(t, sc.initial_speed)
    np.testing.assert_allclose(table["capstan_angle"] * R, np.asarray(k.position),
                               atol=1e-12)
    # replayed through simulate, the rim follows the law between the cycles too
    replay = df.TabulatedLaw(t, table["capstan_angle"] * R, table["capstan_speed"] * R)
    sol = df.simulate(sc.params, sc.initial_speed, replay, duration=12.0, dt_save=0.001)
    exact = sc.law.kinematics(sol.t, sc.initial_speed).position
    assert float(np.max(np.abs(np.asarray(sol.capstan_angle) * R - exact))) <= 1e-6


def test_export_of_a_car_law_goes_through_the_planner(tmp_path):
    sc_path = tmp_path / "car.toml"
    sc_path.write_text(PLANNER)
    table = df.setpoint_table(df.load_scenario(sc_path), 0.01)
    sol = df.load_scenario(sc_path).run(dt_save=0.01)
    np.testing.assert_array_equal(table["capstan_speed"], np.asarray(sol.capstan_speed))


def test_export_bad_input_is_one_line_exit_2(tmp_path, capsys):
    sc_path = tmp_path / "law.toml"
    sc_path.write_text(CAPSTAN)
    out = tmp_path / "x.csv"
    assert main(["export", str(sc_path), "--cycle", "0", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--cycle" in err[0] and "s" in err[0]
    assert not out.exists()
