"""Log formats engineers use (issue 13, part 5): MATLAB .mat logs, the logger's own
column names (``columns=`` / ``--columns``) and ``Log.from_arrays``."""

import numpy as np
import pytest
from scipy.io import savemat

import difffun as df


def _log():
    t = np.linspace(0.0, 2.0, 201)
    return df.Log.from_arrays(t, name="bed", car1_speed=3.0 - 0.25 * t,
                              wire1_tension=2e4 + 10.0 * np.sin(t))


def test_mat_log_reads_back_the_same_values(tmp_path):
    log = _log()
    path = tmp_path / "bed.mat"
    savemat(path, {"t": log.t, **log.channels})
    back = df.read_log(path)
    assert back.name == "bed" and back.names == log.names
    np.testing.assert_array_equal(back.t, log.t)
    for c in log.names:
        np.testing.assert_array_equal(back[c], log[c])


def test_logger_names_are_mapped_in_csv_and_mat(tmp_path):
    log = _log()
    csv = tmp_path / "plc.csv"
    rows = np.column_stack([log.t, log["car1_speed"], log["wire1_tension"]])
    np.savetxt(csv, rows, delimiter=",", header="time,v_car1,F_rope1", comments="")
    mapping = "time=t,v_car1=car1_speed,F_rope1=wire1_tension"
    back = df.read_log(csv, columns=mapping)
    np.testing.assert_allclose(back["wire1_tension"], log["wire1_tension"], rtol=1e-15)
    mat = tmp_path / "plc.mat"
    savemat(mat, {"time": log.t, "v_car1": log["car1_speed"],
                  "F_rope1": log["wire1_tension"]})
    back = df.read_log(mat, columns={"time": "t", "v_car1": "car1_speed",
                                     "F_rope1": "wire1_tension"})
    np.testing.assert_array_equal(back["car1_speed"], log["car1_speed"])
    # without the mapping, the logger's names are refused by name
    with pytest.raises(df.DifffunInputError, match="unknown column .time.*--columns"):
        df.read_log(mat)


@pytest.mark.parametrize("columns, match", [
    ("time", "logger_name=model_name"),
    ("time=tt", "'tt' is not a model column"),
    ({"v": "car1_sped"}, "did you mean 'car1_speed'"),
])
def test_bad_column_mappings_are_named(tmp_path, columns, match):
    path = tmp_path / "x.csv"
    path.write_text("t,car1_speed\n0,1\n1,1\n")
    with pytest.raises(df.DifffunInputError, match=match):
        df.read_log(path, columns=columns)


def test_bad_mat_files_are_refused_with_the_variable(tmp_path):
    path = tmp_path / "bad.mat"
    savemat(path, {"t": np.arange(5.0), "car1_speed": np.ones((2, 3))})
    with pytest.raises(df.DifffunInputError, match="'car1_speed' must be a numeric vector"):
        df.read_log(path)
    savemat(path, {"t": np.arange(5.0), "car1_speed": np.ones(4)})
    with pytest.raises(df.DifffunInputError, match="different lengths"):
        df.read_log(path)
    savemat(path, {"car1_speed": np.ones(4)})
    with pytest.raises(df.DifffunInputError, match="no 't' column"):
        df.read_log(path)
    (tmp_path / "junk.mat").write_bytes(b"not a mat file at all")
    with pytest.raises(df.DifffunInputError, match="cannot be read as a .mat file"):
        df.read_log(tmp_path / "junk.mat")


def test_trajectories_and_logs_write_mat_with_units(tmp_path):
    """Solution.to_csv / Log.to_csv write .mat by extension, with a units entry that
    read_log checks; `difffun simulate --format mat --log X.mat` writes both."""
    import json

    from difffun._cli import main  # the CLI entry point, run in-process (on purpose)

    scen = tmp_path / "c.toml"
    scen.write_text('case = "C"\n[law]\nkind = "cycloidal"\nduration = 6.0\non = "capstan"\n'
                    '[run]\nduration = 8.0\n')
    out = tmp_path / "o"
    rc = main(["simulate", str(scen), "--out", str(out), "--format", "mat",
               "--log", str(tmp_path / "log.mat"), "--noise", "car1_speed=0.01"])
    assert rc == 0
    back = df.read_log(out / "c.mat")
    summary = json.loads((out / "summary.json").read_text())
    assert back.names == tuple(c for c in df.COLUMNS if c != "t")
    assert back.duration == pytest.approx(8.0)
    assert summary["cases"]["c"]["car1_stop_distance"] == pytest.approx(
        abs(float(back["car1_position"][-1])), rel=1e-12)
    log = df.read_log(tmp_path / "log.mat")
    assert log.names == ("car1_speed",)
    # a units entry that disagrees with the model's is refused, naming the column
    from scipy.io import loadmat
    raw = loadmat(tmp_path / "log.mat")
    savemat(tmp_path / "kmh.mat", {"t": raw["t"], "car1_speed": raw["car1_speed"],
                                   "units": "t=s;car1_speed=km/h"})
    with pytest.raises(df.DifffunInputError, match="'car1_speed' is in 'km/h'"):
        df.read_log(tmp_path / "kmh.mat")


def test_cli_columns_mapping_errors_are_one_line_exit_2(tmp_path, capsys):
    from difffun._cli import main  # the CLI entry point, run in-process (on purpose)

    log = tmp_path / "plc.csv"
    log.write_text("time,v1\n0,3\n1,2.9\n")
    scen = tmp_path / "s.toml"
    scen.write_text('case = "C"\n')
    out = tmp_path / "fit"
    for columns, match in (("time=t,v1=car1_sped", "did you mean 'car1_speed'"),
                           ("time", "logger_name=model_name")):
        rc = main(["identify", str(log), "--scenario", str(scen), "--fit",
                   "car_damping", "--columns", columns, "--out", str(out)])
        err = capsys.readouterr().err
        assert rc == 2 and len(err.strip().splitlines()) == 1 and match in err, err
        assert not out.exists()


def test_csv_outputs_carry_a_units_file_that_read_log_checks(tmp_path):
    from difffun._cli import main  # the CLI entry point, run in-process (on purpose)

    scen = tmp_path / "c.toml"
    scen.write_text('case = "C"\n[law]\nkind = "cycloidal"\nduration = 6.0\non = "capstan"\n'
                    '[run]\nduration = 8.0\n')
    out = tmp_path / "o"
    assert main(["simulate", str(scen), "--out", str(out),
                 "--log", str(tmp_path / "log.csv"), "--noise", "car1_speed=0.01"]) == 0
    import json

    units = json.loads((out / "c.units.json").read_text())
    assert units == df.COLUMN_UNITS
    assert json.loads((tmp_path / "log.units.json").read_text()) == {
        "t": "s", "car1_speed": "m/s"}
    assert df.read_log(out / "c.csv").names[0] == "capstan_angle"
    (tmp_path / "log.units.json").write_text('{"t": "s", "car1_speed": "km/h"}')
    with pytest.raises(df.DifffunInputError, match="'car1_speed' is in 'km/h'"):
        df.read_log(tmp_path / "log.csv")
    (tmp_path / "log.units.json").write_text("[1, 2]")
    with pytest.raises(df.DifffunInputError, match="must map column names"):
        df.read_log(tmp_path / "log.csv")


def test_parquet_logs_and_trajectories_round_trip_with_units(tmp_path):
    """Parquet by extension: Log.to_csv / Solution.to_csv write it (units in each
    field's metadata), read_log reads it back exactly and checks those units;
    `difffun simulate --format parquet --log X.parquet` writes both."""
    pa = pytest.importorskip("pyarrow")  # in the test extra; optional for users
    import pyarrow.parquet as pq

    from difffun._cli import main  # the CLI entry point, run in-process (on purpose)

    log = _log()
    path = tmp_path / "bed.parquet"
    log.to_csv(path)
    assert not (tmp_path / "bed.units.json").exists()  # the file holds its units
    back = df.read_log(path)
    assert back.names == log.names
    np.testing.assert_array_equal(back.t, log.t)
    np.testing.assert_array_equal(back["wire1_tension"], log["wire1_tension"])
    field = pq.read_schema(path).field("wire1_tension")
    assert field.metadata[b"unit"] == b"N"
    # the logger's own names and units, as a plant historian would export them
    tbl = pa.table({"time": log.t, "v1": log["car1_speed"]},
                   schema=pa.schema([pa.field("time", pa.float64()),
                                     pa.field("v1", pa.float64(),
                                              metadata={"unit": "km/h"})]))
    pq.write_table(tbl, tmp_path / "plc.parquet")
    with pytest.raises(df.DifffunInputError, match="'v1' is in 'km/h'"):
        df.read_log(tmp_path / "plc.parquet", columns="time=t,v1=car1_speed")
    # a writer's own columns (pandas' index) are not logged data
    pq.write_table(pa.table({"t": log.t, "car1_speed": log["car1_speed"],
                             "__index_level_0__": np.arange(log.t.size)}),
                   tmp_path / "pd.parquet")
    assert df.read_log(tmp_path / "pd.parquet").names == ("car1_speed",)
    pq.write_table(pa.table({"t": [0.0, 1.0, None], "car1_speed": [1.0, 2.0, 3.0]}),
                   tmp_path / "gap.parquet")
    with pytest.raises(df.DifffunInputError, match="'t' has 1 missing values"):
        df.read_log(tmp_path / "gap.parquet")
    pq.write_table(pa.table({"t": [0.0, 1.0], "car1_speed": ["a", "b"]}),
                   tmp_path / "text.parquet")
    with pytest.raises(df.DifffunInputError, match="'car1_speed' must be a numeric"):
        df.read_log(tmp_path / "text.parquet")
    (tmp_path / "junk.parquet").write_bytes(b"not parquet")
    with pytest.raises(df.DifffunInputError, match="cannot be read as Parquet"):
        df.read_log(tmp_path / "junk.parquet")

    scen = tmp_path / "c.toml"
    scen.write_text('case = "C"\n[law]\nkind = "cycloidal"\nduration = 6.0\non = "capstan"\n'
                    '[run]\nduration = 8.0\n')
    out = tmp_path / "o"
    assert main(["simulate", str(scen), "--out", str(out), "--format", "parquet",
                 "--log", str(tmp_path / "log.parquet")]) == 0
    traj = df.read_log(out / "c.parquet")
    assert traj.names == tuple(c for c in df.COLUMNS if c != "t")
    assert traj.duration == pytest.approx(8.0)
    assert df.read_log(tmp_path / "log.parquet").names == traj.names


def test_python_writers_put_the_units_file_beside_a_csv(tmp_path):
    """Solution.to_csv and Log.to_csv write X.units.json with a CSV, as the CLI does."""
    import json

    sol = df.paper_scenario("C").run()
    sol.to_csv(tmp_path / "run.csv")
    assert json.loads((tmp_path / "run.units.json").read_text()) == df.COLUMN_UNITS
    _log().to_csv(tmp_path / "log.csv")
    assert json.loads((tmp_path / "log.units.json").read_text()) == {
        "t": "s", "car1_speed": "m/s", "wire1_tension": "N"}
    assert df.read_log(tmp_path / "run.csv").duration == pytest.approx(float(sol.t[-1]))


def test_parquet_without_pyarrow_names_the_extra(tmp_path, monkeypatch):
    import builtins

    real = builtins.__import__

    def no_pyarrow(name, *a, **k):
        if name.startswith("pyarrow"):
            raise ImportError(name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_pyarrow)
    with pytest.raises(df.DifffunInputError, match=r"difffun\[parquet\]"):
        _log().to_csv(tmp_path / "x.parquet")
    assert list(tmp_path.iterdir()) == []
    # the CLI says so before the run: exit 2, one line, nothing written
    from difffun._cli import main  # the CLI entry point, run in-process (on purpose)

    scen = tmp_path / "c.toml"
    scen.write_text('case = "C"\n')
    assert main(["simulate", str(scen), "--out", str(tmp_path / "o"), "--format",
                 "parquet"]) == 2
    assert not (tmp_path / "o").exists()
