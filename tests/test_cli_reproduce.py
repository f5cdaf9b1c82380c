"""`difffun reproduce` end to end."""

import csv
import json

import numpy as np

import difffun as df
from difffun._cli import main  # the CLI entry point, run in-process (on purpose)


def test_reproduce_writes_summary_csvs_and_figures(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out), "--cases", "A,C"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["cases"]) == {"A", "C"}
    for case in ("A", "C"):
        assert set(summary["cases"][case]) == set(df.METRIC_NAMES)
        with open(out / f"case_{case}.csv") as f:
            rows = list(csv.reader(f))
        assert rows[0] == list(df.COLUMNS)
        data = np.array(rows[1:], dtype=float)
        assert data.shape == (2401, len(df.COLUMNS))
        # the CSV is the run: car 1's peak acceleration is the metric
        col = rows[0].index("car1_acceleration")
        assert np.max(np.abs(data[:, col])) == summary["cases"][case]["car1_peak_acceleration"]
        assert (out / f"case_{case}.png").stat().st_size > 10_000
    assert summary["cases"]["A"]["wire2_min_tension"] < 0
    assert 0.4 <= summary["cases"]["C"]["car2_peak_acceleration"] <= 0.5
    assert "params" in summary and "car_mass" in json.dumps(summary["params"])
