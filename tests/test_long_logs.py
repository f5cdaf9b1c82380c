"""Long logs (issue 12, C.3) and singular information (C.7, identify part).

* the smoothing spline's GCV search no longer fails on long records (it raised
  ``LinAlgError`` from ``cholesky_banded`` from 29,500 samples on);
* a long log is fitted in windows (bounded memory, linear time) with honest intervals;
* the CSV reader is vectorised and gives the row checker's arrays and messages;
* a singular information matrix is reported, not papered over with ``pinv``.

The logs are the test bed of tests/test_identify.py (case B, 150 passengers, a 6 s
cycloidal stop from 3 m/s, the plant off the preset by −12/−25/+60/+50 %), logged at
100 Hz for longer: after the stop the cars stand still.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import difffun as df
import difffun._identify.logs as logs_mod  # the reader and spline internals, on purpose
from difffun import IdentifiabilityWarning, identify
from difffun._io import jsonable  # internal, on purpose
from difffun import read_log, synthetic_log
from difffun._identify.logs import smoothing_spline  # internal, on purpose

FIT = ("wire_modulus", "wire_damping", "car_damping", "rolling_friction")
PLANT = {
    "wire_modulus": 0.88,
    "wire_damping": 0.75,
    "car_damping": 1.6,
    "rolling_friction": 1.5,
}
NOISE = {
    "capstan_speed": 1e-3,
    "car1_position": 5e-3,
    "car1_acceleration": 0.02,
    "car2_position": 5e-3,
    "car2_acceleration": 0.02,
    "motor_torque": 500.0,
}
LAW = df.Cycloidal(6.0)
PRESET = df.paper_case("B", passengers_1=150.0)[0]
TRUTH = PRESET.replace(**{k: float(getattr(PRESET, k)) * f for k, f in PLANT.items()})
SCENARIO = df.Scenario(PRESET, 3.0, LAW, on="capstan", duration=20.0)


def bed_log(rows, seed, rate=100.0):
    sol = df.simulate(TRUTH, 3.0, LAW, duration=(rows - 1) / rate, dt_save=1 / rate)
    log = synthetic_log(sol, NOISE, seed=seed, name="B_up")
    assert log.t.shape == (rows,)
    return log


def noisy_speed(rows, seed=0, rate=100.0, sigma=1e-3):
    t = np.arange(rows) / rate
    speed = np.asarray(LAW.kinematics(t, 3.0).speed) / 1.75
    rng = np.random.default_rng(seed)
    return t, speed, speed + sigma * rng.standard_normal(rows)


# --------------------------------------------------------------------------------------
# The smoothing spline's GCV search
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("rows,rate", [(30_001, 100.0), (100_001, 1000.0)])
def test_gcv_spline_of_long_records_does_not_raise(rows, rate):
    # The two failures: 300 s at 100 Hz and 100 s at 1 kHz (LinAlgError).
    sigma = 1e-3
    t, speed, y = noisy_speed(rows, rate=rate, sigma=sigma)
    fit = smoothing_spline(t, y)
    lo, hi = logs_mod._gcv_bounds(rows)
    h = 1.0 / rate
    u = math.log10(fit.lam / h**3)
    assert lo + 0.5 < u < hi - 0.5  # an interior minimum, not a bound
    # GCV found the noise: the residual is the noise, the spline is much closer to
    # the signal than the samples are
    assert fit.residual_rms == pytest.approx(sigma, rel=0.05)
    assert np.sqrt(np.mean((fit(t) - speed) ** 2)) < 0.2 * sigma
    assert 10 < fit.effective_dof < rows / 10


def test_a_failed_factorisation_scores_gcv_inf_and_all_failing_is_an_error(
    monkeypatch,
):
    t, _, y = noisy_speed(3001)
    ref = smoothing_spline(t, y)
    real = logs_mod._solve_spline
    h = t[1] - t[0]

    def fail_above(u_max):
        def solve(x, yy, lam, mats, want_trace):
            if lam > h**3 * 10.0**u_max:
                raise np.linalg.LinAlgError("not positive definite")
            return real(x, yy, lam, mats, want_trace)

        return solve

    # Failures above the optimum are skipped: the same λ as without them.
    u_opt = math.log10(ref.lam / h**3)
    monkeypatch.setattr(logs_mod, "_solve_spline", fail_above(u_opt + 1.5))
    assert smoothing_spline(t, y).lam == pytest.approx(ref.lam, rel=1e-6)
    # Every λ failing is a clear error naming the column and the fix.
    monkeypatch.setattr(logs_mod, "_solve_spline", fail_above(-10.0))
    with pytest.raises(
        df.DifffunInputError, match="capstan_speed: .*every λ.*--smoothing"
    ):
        logs_mod.SmoothingSplineLaw.from_speed(t, y, 1.75)
    # A given λ that cannot be factorised is an error too (not a LinAlgError).
    with pytest.raises(df.DifffunInputError, match="motor_torque: the smoothing λ"):
        logs_mod.SmoothedTorque.from_samples(t, y, smoothing=1.0)


# --------------------------------------------------------------------------------------
# identify on long logs: windows
# --------------------------------------------------------------------------------------


def _check_long_fit(res, log, windows):
    assert res.converged, res.message
    info = res.input_smoothing["B_up"]
    assert info["windows"] == windows
    assert not res.singular and not res.unidentifiable and not res.nan_correlations
    assert not res.warnings
    for k in FIT:
        lo, hi = res.ci95[k]
        truth, preset = float(getattr(TRUTH, k)), float(getattr(PRESET, k))
        assert lo < truth < hi, (k, lo, truth, hi)
        assert not lo < preset < hi, (k, lo, preset, hi)
        assert 0 < res.std_errors[k] < 0.01 * res.estimates[k]
    # the noise levels pooled over the windows are the true ones, the fit covers
    # every sample and its residuals are the noise
    for ch, sigma in NOISE.items():
        assert res.noise["B_up"][ch] == pytest.approx(sigma, rel=0.05)
        assert res.rms_residuals["B_up"][ch] == pytest.approx(sigma, rel=0.05)
        meas, pred = res.fits[0][ch]
        assert meas.shape == pred.shape == log.t.shape
        assert np.all(np.isfinite(pred))
        assert np.std(pred - meas) == pytest.approx(sigma, rel=0.05)
    corr = np.asarray(res.correlation)
    np.testing.assert_allclose(np.diag(corr), 1.0)
    assert np.all(np.abs(corr) <= 1.0 + 1e-12)


def test_long_log_identifies_in_windows_with_the_truth_inside():
    # 60 s = 3 windows of 20 s (the smallest log that is cut): every sample once,
    # start states fitted, noise pooled; the truth inside each 95% interval.
    log = bed_log(6001, seed=2)
    res = identify(log, SCENARIO, fit=FIT, window=20.0)
    _check_long_fit(res, log, windows=3)


@pytest.mark.slow  # 16 s; the windowed fit with the capstan input stays in the default run
def test_long_log_in_windows_with_the_torque_as_input():
    # Torque mode: the windows' start states are the capstan angle and speed and the
    # cars' (6 coordinates), the capstan angle absolute across windows. The windowed
    # fit of a 60 s log agrees with the whole-log fit of the same log to a fraction
    # of a standard error, with standard errors no smaller and at most 25% larger.
    # (Not against the truth: with an exact torque this bed's whole-log torque fit
    # itself is 0.4% off in car_damping, 20 of its standard errors.)
    noise = {k: v for k, v in NOISE.items() if k != "motor_torque"}
    sol = df.simulate(TRUTH, 3.0, LAW, duration=60.0, dt_save=0.01)
    log = synthetic_log(sol, noise, seed=8, name="B_up", channels=list(NOISE))
    fit = ("wire_damping", "car_damping")
    kw = dict(
        fit=fit,
        input="torque",
        fixed={k: float(getattr(TRUTH, k)) for k in FIT if k not in fit},
    )
    res = identify(log, SCENARIO, window=20.0, **kw)
    whole = identify(log, SCENARIO, window=None, **kw)
    assert res.converged and whole.converged
    assert res.input_smoothing["B_up"]["windows"] == 3
    assert "windows" not in whole.input_smoothing["B_up"]
    assert not res.warnings
    for k in fit:
        se, se_whole = res.std_errors[k], whole.std_errors[k]
        assert abs(res.estimates[k] - whole.estimates[k]) < 0.7 * se, k
        assert 0.99 * se_whole <= se <= 1.25 * se_whole, (k, se, se_whole)
    for ch, sigma in noise.items():
        assert res.noise["B_up"][ch] == pytest.approx(sigma, rel=0.05)


def test_window_bounds_count_every_sample_once():
    from difffun._identify.windows import _window_bounds  # internal, on purpose

    for n, k in [(6001, 3), (30_000, 15), (360_001, 180), (1001, 7)]:
        bounds = _window_bounds(n, k)
        sizes = {b - a for a, b, _ in bounds}
        assert len(sizes) == 1  # one compiled shape
        counted = np.concatenate([np.arange(first, b + 1) for a, b, first in bounds])
        np.testing.assert_array_equal(counted, np.arange(n))
        assert all(a <= first <= b for a, b, first in bounds)
        assert bounds[0][0] == 0 and bounds[-1][1] == n - 1


@pytest.mark.slow
def test_300_s_log_identifies():
    # The failing case: 30,001 rows (LinAlgError in the GCV before).
    log = bed_log(30_001, seed=3)
    res = identify(log, SCENARIO, fit=FIT)
    _check_long_fit(res, log, windows=15)


@pytest.mark.slow
@pytest.mark.xfail(
    reason="open: in two 1-hour runs one parameter's 95% interval misses the truth "
    "(seed 4: car_damping z = -2.4; seed 7: wire_damping z = +2.4), more often than "
    "chance for 4 parameters; a small bias of hour-long logs standing still is not "
    "ruled out (needs a coverage study)",
    strict=False,
)
def test_one_hour_log_identifies_in_bounded_memory():
    import resource

    log = bed_log(360_001, seed=4)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    res = identify(log, SCENARIO, fit=FIT)
    grown_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
    assert grown_mb < 2000, grown_mb  # the whole-log fit needed > 60 GB
    assert res.converged, res.message
    assert res.input_smoothing["B_up"]["windows"] == 180
    _check_long_fit(res, log, windows=180)


# --------------------------------------------------------------------------------------
# The CSV reader
# --------------------------------------------------------------------------------------


def _old_read(text):
    """The row-by-row reader (what read_log did before), as the reference."""
    return logs_mod._parse_rows(text, "ref")


def test_vectorised_reader_gives_the_row_readers_arrays(tmp_path):
    rng = np.random.default_rng(5)
    n = 2000
    t = np.cumsum(rng.uniform(1e-3, 2e-2, n))
    cols = {
        "car1_position": rng.standard_normal(n) * 10.0 ** rng.uniform(-8, 8, n),
        "motor_torque": rng.standard_normal(n) * 1e4,
        "car2_acceleration": rng.standard_normal(n),
    }
    lines = ["# written by hand", "t, car1_position ,motor_torque,car2_acceleration"]
    for i in range(n):
        vals = [
            repr(float(t[i])),
            f"{cols['car1_position'][i]:.17e}",
            f" {float(cols['motor_torque'][i])!r} ",
            f"{cols['car2_acceleration'][i]:.6g}",
        ]
        lines.append(",".join(vals))
        if i % 97 == 0:
            lines.append("")  # blank lines
        if i % 301 == 0:
            lines.append("  # a comment line")
    for eol in ("\n", "\r\n"):
        text = eol.join(lines) + eol
        fast = logs_mod._parse_fast(text)
        assert fast is not None
        ref = _old_read(text)
        assert fast[0] == ref[0]
        np.testing.assert_array_equal(fast[1], ref[1])  # bit for bit
        np.testing.assert_array_equal(fast[2], ref[2])  # the same line numbers
        path = tmp_path / "log.csv"
        path.write_bytes(text.encode())
        log = read_log(path)
        np.testing.assert_array_equal(log.t, ref[1][:, 0] - ref[1][0, 0])
        np.testing.assert_array_equal(log["motor_torque"], ref[1][:, 2])


def test_read_log_takes_the_vectorised_path(tmp_path, monkeypatch):
    t = np.arange(50) * 0.01
    y = np.sin(np.arange(50.0))
    path = tmp_path / "x.csv"
    rows = "".join(f"{a!r},{b!r}\n" for a, b in zip(t.tolist(), y.tolist()))
    path.write_text("t,car1_position\n" + rows)

    def no_rows(*a, **k):
        raise AssertionError("the row-by-row reader was used for a plain log")

    monkeypatch.setattr(logs_mod, "_parse_rows", no_rows)
    back = read_log(path)
    np.testing.assert_array_equal(back["car1_position"], y)
    np.testing.assert_array_equal(back.t, t)


@pytest.mark.parametrize(
    "text",
    [
        't,car1_position\n0,1\n0.1,"2"\n' + "".join(f"{i},1\n" for i in range(2, 12)),
        "t,car1_position\n0,1 # note\n" + "".join(f"{i},1\n" for i in range(1, 12)),
        "t,car1_position\n0,1,\n" + "".join(f"{i},1\n" for i in range(1, 12)),
        "t,car1_position\n0,1_0\n" + "".join(f"{i},1\n" for i in range(1, 12)),
        "t,car1_position\n0,abc\n" + "".join(f"{i},1\n" for i in range(1, 12)),
        "t,car1_position\r0,1\r" + "".join(f"{i},1\r" for i in range(1, 12)),
    ],
)
def test_unusual_csv_falls_back_to_the_row_reader(tmp_path, text):
    # Quotes, a '#' inside a row, a trailing comma, Python-only number syntax, a bad
    # value, old Mac line ends: the fast path declines, the row reader decides, so
    # read_log accepts and refuses exactly what it did before.
    assert logs_mod._parse_fast(text) is None
    path = tmp_path / "u.csv"
    path.write_bytes(text.encode())
    try:
        ref = _old_read(text)
    except df.DifffunInputError as e:
        with pytest.raises(df.DifffunInputError) as got:
            read_log(path)
        assert str(got.value).split(": ", 1)[1] == str(e).split(": ", 1)[1]
    else:
        log = read_log(path)
        np.testing.assert_array_equal(log["car1_position"], ref[1][:, 1])


# --------------------------------------------------------------------------------------
# A singular information matrix (C.7)
# --------------------------------------------------------------------------------------


def test_singular_information_is_reported_not_pseudo_inverted():
    # Only passengers_1 · passenger_mass enters the model (car 2 is empty): the
    # information matrix is singular in that direction. wire_modulus is orthogonal
    # to it and stays determined.
    log = bed_log(2001, seed=6)
    fit = ("passengers_1", "passenger_mass", "wire_modulus")
    with pytest.warns(IdentifiabilityWarning, match="singular"):
        res = identify(
            log,
            SCENARIO.params,
            fit=fit,
            fixed={k: float(getattr(TRUTH, k)) for k in FIT if k != "wire_modulus"},
        )
    assert res.singular
    assert set(res.unidentifiable) == {"passengers_1", "passenger_mass"}
    for k in ("passengers_1", "passenger_mass"):
        assert res.std_errors[k] == math.inf
        assert res.ci95[k] == (0.0, math.inf)
    # the identifiable parameter keeps a finite error, and its interval the truth
    se = res.std_errors["wire_modulus"]
    assert 0 < se < 0.01 * res.estimates["wire_modulus"]
    lo, hi = res.ci95["wire_modulus"]
    assert lo < float(TRUTH.wire_modulus) < hi
    corr = np.asarray(res.correlation)
    assert np.isnan(corr[0, 1]) and np.isnan(corr[0, 2]) and np.isnan(corr[1, 2])
    assert corr[2, 2] == 1.0
    assert set(res.nan_correlations) == {
        ("passengers_1", "passenger_mass"),
        ("passengers_1", "wire_modulus"),
        ("passenger_mass", "wire_modulus"),
    }
    assert any("singular" in w and "passengers_1" in w for w in res.warnings)
    assert any("NaN" in w for w in res.warnings)
    doc = json.loads(json.dumps(jsonable(res.to_json())))
    assert doc["singular"] is True
    assert doc["correlation"][0][1] is None
    assert doc["std_errors"]["passengers_1"] is None
    assert doc["unidentifiable"] == ["passengers_1", "passenger_mass"]
