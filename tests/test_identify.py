"""Grey-box identification (issue 4): logs, input reconstruction, identify, CLI.

Test bed (see experiments/identify_wire.py, which runs the same one): two 20 s braking
manoeuvres logged at 100 Hz with the capstan imposing a 6 s cycloidal stop from 3 m/s
(peak 1 m/s²):

* ``B_up``: case B geometry (car 1 on a 39 m wire, near the upper station),
  v0 = +3 m/s, 150 passengers in car 1;
* ``C_down``: case C geometry (both cars mid-track), v0 = −3 m/s, 60 passengers.

The true plant differs from the paper preset: wire_modulus −12%, wire_damping −25%,
car_damping +60%, rolling_friction +50%. Logged: capstan speed (1e-3 rad/s noise), car
positions (5 mm), car accelerations (0.02 m/s²) and motor torque (500 N m). The fit
starts from the preset. (A gentler 12 s stop excites the wires too little: its Fisher
information gives wire_damping a 2.2% standard error, above the 2% target.)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import difffun as df
from difffun import IdentifiabilityWarning, identify
from difffun._identify.logs import (  # spline and basis internals, on purpose
    MIN_SAMPLES,
    Log,
    SmoothingSplineLaw,
    correction_basis,
    parse_noise,
    read_log,
    smoothing_spline,
    synthetic_log,
)
from difffun._cli import main  # the CLI entry point, run in-process (on purpose)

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
# Accuracy targets of the issue, relative.
TARGETS = {
    "wire_modulus": 0.005,
    "wire_damping": 0.02,
    "car_damping": 0.03,
    "rolling_friction": 0.03,
}
LAW = df.Cycloidal(6.0)
DURATION = 20.0
EXPERIMENTS = {  # name: (paper case, passengers in car 1, v0 m/s)
    "B_up": ("B", 150.0, 3.0),
    "C_down": ("C", 60.0, -3.0),
}


def preset(name):
    case, n1, _ = EXPERIMENTS[name]
    return df.paper_case(case, passengers_1=n1)[0]


def plant(name):
    p = preset(name)
    return p.replace(**{k: float(getattr(p, k)) * f for k, f in PLANT.items()})


TRUTH = {k: float(getattr(plant("B_up"), k)) for k in FIT}
#: The scenario's values, where the fit starts (same in both experiments).
PRESET = {k: float(getattr(preset("B_up"), k)) for k in FIT}


def scenario(name):
    return df.Scenario(
        preset(name), EXPERIMENTS[name][2], LAW, on="capstan", duration=DURATION
    )


@pytest.fixture(scope="module")
def truth_runs():
    return {
        name: df.simulate(plant(name), v0, LAW, duration=DURATION, dt_save=0.01)
        for name, (_, _, v0) in EXPERIMENTS.items()
    }


def bed_logs(truth_runs, seed):
    return [
        synthetic_log(sol, NOISE, seed=1000 * seed + i, name=name)
        for i, (name, sol) in enumerate(truth_runs.items())
    ]


def relative_errors(result):
    return {k: result.estimates[k] / TRUTH[k] - 1.0 for k in FIT}


# --------------------------------------------------------------------------------------
# Logs
# --------------------------------------------------------------------------------------


def _write(path, text):
    path.write_text(text)
    return str(path)


def _csv(rows, header="t,car1_acceleration,car2_position"):
    return header + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n"


GOOD_ROWS = [[0.01 * i, 0.1 * i, 0.02 * i] for i in range(12)]


def test_log_round_trip_any_subset_and_sample_rate(tmp_path, truth_runs):
    sol = truth_runs["B_up"]
    log = synthetic_log(
        sol,
        {"car2_acceleration": 0.02},
        channels=["car1_position", "car2_acceleration"],
        seed=3,
        name="x",
    )
    assert log.names == ("car1_position", "car2_acceleration")
    # exact where no noise is given, noisy where it is
    np.testing.assert_array_equal(log["car1_position"], np.asarray(sol.car1_position))
    noise = log["car2_acceleration"] - np.asarray(sol.car2_acceleration)
    assert 0.018 < np.std(noise) < 0.022
    path = tmp_path / "x.csv"
    log.to_csv(path)
    back = read_log(path)
    assert back.name == "x" and back.names == log.names
    np.testing.assert_allclose(back.t, log.t, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(
        back["car2_acceleration"], log["car2_acceleration"], rtol=1e-11, atol=1e-12
    )
    # any rate, uneven spacing, columns in any order, comments and a later start time
    t = 5.0 + np.cumsum(np.r_[0.0, np.linspace(0.003, 0.05, 30)])
    text = (
        "# a comment\nmotor_torque , t\n"
        + "\n".join(f"{m},{tt}" for m, tt in zip(np.sin(t), t, strict=True))
        + "\n\n"
    )
    uneven = read_log(_write(tmp_path / "u.csv", text))
    assert uneven.names == ("motor_torque",)
    assert uneven.t[0] == 0.0  # shifted: the model starts at the first sample
    np.testing.assert_allclose(uneven.t, t - t[0], atol=1e-12)
    np.testing.assert_allclose(uneven["motor_torque"], np.sin(t), atol=1e-12)


BAD_LOGS = [
    ("car1_acceleration,car2_position\n1,2\n", "no 't' column"),
    (
        _csv(GOOD_ROWS[:5] + [[0.03, 1, 2]] + GOOD_ROWS[6:]),
        r"time is not strictly increasing at row 6 \(line 7\): t = 0.03 s after 0.04 s",
    ),
    (
        _csv(GOOD_ROWS[:3] + [[0.03, float("nan"), 1]] + GOOD_ROWS[4:]),
        r"column 'car1_acceleration' is NaN or inf at row 4 \(line 5\)",
    ),
    (
        _csv(GOOD_ROWS[:7] + [[0.07, 1, "inf"]] + GOOD_ROWS[8:]),
        r"column 'car2_position' is NaN or inf at row 8 \(line 9\)",
    ),
    (
        _csv(GOOD_ROWS, header="t,car1_accel,car2_position"),
        r"unknown column 'car1_accel' \(did you mean 'car1_acceleration'\?\)",
    ),
    (_csv(GOOD_ROWS[: MIN_SAMPLES - 1]), f"too few samples: {MIN_SAMPLES - 1}"),
    (_csv(GOOD_ROWS, header="t,car2_position,car2_position"), "appears twice"),
    (
        _csv(GOOD_ROWS[:2] + [[0.02, "abc", 1]] + GOOD_ROWS[3:]),
        r"column 'car1_acceleration' at row 3 \(line 4\) is not a number: 'abc'",
    ),
    (
        _csv(GOOD_ROWS[:2] + [[0.02, 1]] + GOOD_ROWS[3:]),
        r"row 3 \(line 4\) has 2 values; the header has 3 columns",
    ),
    ("t\n" + "\n".join(str(0.1 * i) for i in range(20)) + "\n", "no column besides t"),
    ("", "the file is empty"),
]


@pytest.mark.parametrize("text,msg", BAD_LOGS)
def test_bad_logs_raise_clear_errors(tmp_path, text, msg):
    path = _write(tmp_path / "bad.csv", text)
    with pytest.raises(df.DifffunInputError, match=msg):
        read_log(path)


def test_missing_log_file_and_bad_log_objects(tmp_path):
    with pytest.raises(df.DifffunInputError, match="not found"):
        read_log(tmp_path / "nope.csv")
    with pytest.raises(df.DifffunInputError, match="NaN or inf at row 2"):
        Log(np.arange(12.0), {"car1_position": np.r_[0.0, np.nan, np.zeros(10)]})
    with pytest.raises(df.DifffunInputError, match="has 3 samples, t has 12"):
        Log(np.arange(12.0), {"car1_position": np.zeros(3)})


def test_noise_option_parsing():
    assert parse_noise("car1_acceleration=0.02, motor_torque=500") == {
        "car1_acceleration": 0.02,
        "motor_torque": 500.0,
    }
    for text, msg in [
        ("car1_accel=0.1", "unknown channel 'car1_accel'.*car1_acceleration"),
        ("motor_torque=-1", "must be a finite standard deviation >= 0"),
        ("motor_torque", "is not channel=sigma"),
        ("motor_torque=1,motor_torque=2", "given twice"),
        ("t=1", "unknown channel 't'"),
    ]:
        with pytest.raises(df.DifffunInputError, match=msg):
            parse_noise(text)


# --------------------------------------------------------------------------------------
# Input reconstruction
# --------------------------------------------------------------------------------------


def test_smoothing_spline_matches_scipy_and_its_trace_is_exact():
    from scipy.interpolate import make_smoothing_spline

    rng = np.random.default_rng(1)
    t = np.sort(rng.uniform(0, 10, 200))
    y = np.sin(t) + 0.1 * rng.standard_normal(t.size)
    tt = np.linspace(0, 10, 1001)
    for lam in (1e-3, 0.1, 3.0):
        ours = smoothing_spline(t, y, lam)
        ref = make_smoothing_spline(t, y, lam=lam)
        np.testing.assert_allclose(ours(tt), ref(tt), atol=1e-6)
        np.testing.assert_allclose(ours(tt, 1), ref(tt, 1), atol=1e-5)
    # the effective dof is the trace of the hat matrix, column by column
    small_t = t[:40]
    hat = np.stack([smoothing_spline(small_t, e, 0.05).values for e in np.eye(40)], 1)
    dof = smoothing_spline(small_t, y[:40], 0.05).effective_dof
    assert dof == pytest.approx(np.trace(hat), rel=1e-10)


def test_gcv_smoothing_of_noisy_speed_and_exact_integral():
    law = df.Cycloidal(6.0)
    t = np.linspace(0.0, 20.0, 2001)
    k = law.kinematics(t, 3.0)
    speed = np.asarray(k.speed)
    rng = np.random.default_rng(0)
    sigma = 1.75e-3
    fit = smoothing_spline(t, speed + sigma * rng.standard_normal(t.size))
    # the spline removes most of the noise (GCV), and the residual is the noise
    err = fit(t) - speed
    assert np.sqrt(np.mean(err**2)) < 0.25 * sigma
    assert fit.residual_rms == pytest.approx(sigma, rel=0.1)
    # the law integrates the spline exactly: d/dt position = speed
    import jax

    rim, _ = SmoothingSplineLaw.from_speed(t, speed / 1.75, 1.75)
    tt = np.linspace(0.0, 20.0, 777)
    kk = jax.jit(lambda s: rim.kinematics(s, 3.0))(tt)
    ref = jax.jit(lambda s: law.kinematics(s, 3.0))(tt)
    np.testing.assert_allclose(
        np.asarray(kk.position), np.asarray(ref.position), atol=2e-7
    )
    np.testing.assert_allclose(np.asarray(kk.speed), np.asarray(ref.speed), atol=1e-7)
    d_pos = jax.jit(jax.vmap(jax.grad(lambda s: rim.kinematics(s, 3.0).position)))(tt)
    np.testing.assert_allclose(np.asarray(d_pos), np.asarray(kk.speed), atol=1e-12)


def test_input_correction_basis_spans_cubic_splines():
    from scipy.interpolate import BSpline

    breaks, basis = correction_basis(20.0, 1.0, integrate=False)
    assert basis.shape == (20, 4, 23)
    knots = np.r_[[0.0] * 3, breaks, [20.0] * 3]
    c = np.random.default_rng(2).standard_normal(23)
    ref = BSpline(knots, c, 3)
    t = np.linspace(0, 20, 333)
    i = np.clip(np.searchsorted(breaks, t, side="right") - 1, 0, 19)
    u = t - breaks[i]
    coef = np.einsum("jmk,k->jm", basis, c)[i]
    ours = sum(coef[:, m] * u**m for m in range(4))
    np.testing.assert_allclose(ours, ref(t), atol=1e-12)


# --------------------------------------------------------------------------------------
# identify
# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def bed_fit(truth_runs):
    logs = bed_logs(truth_runs, seed=1)
    return identify(logs, [scenario(n) for n in EXPERIMENTS], fit=FIT)


def test_identify_recovers_the_plant_within_the_targets(bed_fit):
    res = bed_fit
    assert res.converged, res.message
    errors = relative_errors(res)
    for k in FIT:
        assert abs(errors[k]) <= TARGETS[k], (k, errors[k])
        # the preset (the fit's start) is far outside the interval, the truth (this
        # seed) inside; `lo < estimate < hi` held by construction and proved nothing
        lo, hi = res.ci95[k]
        assert lo <= TRUTH[k] <= hi, (k, lo, TRUTH[k], hi)
        assert not lo <= PRESET[k] <= hi, (k, lo, PRESET[k], hi)
        assert abs(res.std_errors[k] / res.estimates[k]) < TARGETS[k] / 2
    assert res.names == FIT
    assert res.experiments == tuple(EXPERIMENTS)
    corr = np.asarray(res.correlation)
    np.testing.assert_allclose(np.diag(corr), 1.0)
    np.testing.assert_allclose(corr, corr.T, atol=1e-12)
    assert np.all(np.abs(corr) <= 1.0 + 1e-12)
    assert not res.warnings
    # residuals are at the noise level, channel by channel, and the estimated noise
    # levels are the true ones
    for name in EXPERIMENTS:
        for ch, sigma in NOISE.items():
            assert res.rms_residuals[name][ch] == pytest.approx(sigma, rel=0.1)
            assert res.noise[name][ch] == pytest.approx(sigma, rel=0.1)
    assert res.iterations > 0 and res.wall_time_s > 0
    doc = res.to_json()
    json.dumps(doc)  # plain JSON
    for key in (
        "estimates",
        "std_errors",
        "ci95",
        "correlation",
        "rms_residuals",
        "converged",
        "iterations",
        "wall_time_s",
    ):
        assert key in doc


def test_fitted_parameters_reproduce_the_measured_signals(bed_fit, truth_runs):
    # The fitted model, run forward, follows the noise-free truth much more closely
    # than the noise: the fit explains the signals, not the noise.
    res = bed_fit
    for i, name in enumerate(EXPERIMENTS):
        fitted = res.fits[i]
        truth = truth_runs[name]
        for ch in ("car1_acceleration", "car2_acceleration", "motor_torque"):
            _, pred = fitted[ch]
            err = pred - np.asarray(getattr(truth, ch))
            assert np.sqrt(np.mean(err**2)) < 0.2 * NOISE[ch], (name, ch)


def test_fit_observes_the_model_exactly_as_the_drives_do(truth_runs):
    # identify evaluates the outputs at the log times from the input's samples
    # (_observe); that must be what the drives' motion() gives (the simulator's
    # outputs), in both input modes, at arbitrary states.
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from difffun import model
    from difffun._identify.logs import SmoothedTorque  # internal, on purpose
    from difffun._identify.residuals import _observe  # internal, on purpose

    log = bed_logs(truth_runs, seed=1)[0]
    p = plant("B_up")
    rng = np.random.default_rng(3)
    idx = rng.choice(log.t.size, 16, replace=False)
    ts = log.t[idx]
    law, _ = SmoothingSplineLaw.from_speed(
        log.t, log["capstan_speed"], 1.75, correction=0.5
    )
    law = eqx.tree_at(lambda w: w.corr, law, jnp.asarray(rng.normal(0, 1e-3, 43)))
    torque, _ = SmoothedTorque.from_samples(log.t, log["motor_torque"], correction=0.5)
    torque = eqx.tree_at(lambda w: w.corr, torque, jnp.asarray(rng.normal(0, 50, 43)))
    for mode, drive, holder, moving in (
        ("capstan", df.CapstanKinematics(law), law, [0, 3, 0, 3]),  # x1 v1 x2 v2
        ("torque", df.MotorTorque(torque), torque, [0, 3 / 1.75, 0, 3, 0, 3]),
    ):
        ys = jnp.asarray(rng.normal(0, 0.1, (16, len(moving))) + np.asarray(moving))
        base, basis = holder.samples(ts)
        inp = jnp.asarray(base + basis @ np.asarray(holder.corr))

        @jax.jit
        def both(ys, inp, drive=drive, mode=mode):
            st = model.initial_statics(p, 3.0)
            sig = _observe(p, st, mode, ys, inp)
            m = jax.vmap(lambda t, y: drive.motion(t, y, p, st, 3.0))(
                jnp.asarray(ts), ys
            )
            return sig, m

        sig, m = both(ys, inp)
        R = 1.75
        pairs = {
            "capstan_angle": m.s / R,
            "capstan_speed": m.vs / R,
            "capstan_acceleration": m.acc_s / R,
            "car1_acceleration": m.a1,
            "car2_acceleration": m.a2,
            "wire1_tension": m.tension1,
            "wire2_tension": m.tension2,
            "motor_torque": m.torque,
        }
        for ch, ref in pairs.items():
            np.testing.assert_allclose(
                np.asarray(sig[ch]),
                np.asarray(ref),
                rtol=1e-11,
                atol=1e-9,
                err_msg=f"{mode} {ch}",
            )


@pytest.mark.parametrize("factors", [(2.0, 0.5, 2.0, 0.5), (0.5, 2.0, 0.5, 2.0)])
def test_fit_converges_from_a_guess_two_times_off(truth_runs, bed_fit, factors):
    logs = bed_logs(truth_runs, seed=1)
    start = {k: TRUTH[k] * f for k, f in zip(FIT, factors, strict=True)}
    res = identify(logs, [scenario(n) for n in EXPERIMENTS], fit=FIT, initial=start)
    assert res.converged, res.message
    assert res.initial == start
    # the same minimum as from the preset
    for k in FIT:
        assert res.estimates[k] == pytest.approx(
            bed_fit.estimates[k], rel=0.05 * TARGETS[k]
        )


def test_a_fit_that_cannot_converge_says_so(truth_runs):
    logs = bed_logs(truth_runs, seed=1)
    res = identify(
        logs,
        [scenario(n) for n in EXPERIMENTS],
        fit=FIT,
        initial={k: TRUTH[k] * 2 for k in FIT},
        max_iterations=2,
        warn=False,
    )
    assert not res.converged
    assert "iteration limit" in res.message
    assert any("did not converge" in w for w in res.warnings)
    assert "NOT CONVERGED" in res.summary()


def test_multistart_keeps_the_best_start(truth_runs, bed_fit):
    logs = bed_logs(truth_runs, seed=1)
    res = identify(
        logs,
        [scenario(n) for n in EXPERIMENTS],
        fit=FIT,
        initial={k: TRUTH[k] * 2 for k in FIT},
        starts=2,
        seed=5,
        start_spread=2.0,
    )
    assert len(res.starts) == 2 and res.converged
    assert res.starts[0]["start"] == pytest.approx({k: TRUTH[k] * 2 for k in FIT})
    best = min(s["objective"] for s in res.starts if s["converged"])
    assert res.objective <= best + 1e-6 * abs(best)
    for k in FIT:
        assert res.estimates[k] == pytest.approx(
            bed_fit.estimates[k], rel=0.05 * TARGETS[k]
        )


def test_unidentifiable_parameters_get_a_warning(truth_runs):
    # Only the product passengers_1 · passenger_mass enters the model (car 2 is empty).
    log = bed_logs(truth_runs, seed=2)[0]
    with pytest.warns(IdentifiabilityWarning, match="ill-conditioned|no information"):
        res = identify(
            log,
            scenario("B_up").params,
            fit=["passengers_1", "passenger_mass"],
            fixed={k: TRUTH[k] for k in FIT},
            input_correction=None,
        )
    assert res.condition_number > 1e6
    assert res.warnings


def test_torque_input_drives_the_full_model(truth_runs):
    # The logged motor torque drives the three-body model; the capstan speed and the
    # cars are outputs. Exact torque, noisy outputs, one experiment.
    name = "C_down"
    noise = {k: v for k, v in NOISE.items() if k != "motor_torque"}
    log = synthetic_log(
        truth_runs[name], noise, seed=7, name=name, channels=list(NOISE)
    )
    res = identify(
        log,
        scenario(name),
        fit=["wire_damping", "car_damping"],
        input="torque",
        fixed={
            "wire_modulus": TRUTH["wire_modulus"],
            "rolling_friction": TRUTH["rolling_friction"],
        },
    )
    assert res.converged, res.message
    for k in ("wire_damping", "car_damping"):
        assert abs(res.estimates[k] / TRUTH[k] - 1) <= TARGETS[k], k
    assert res.input_smoothing[name]["input"] == "motor_torque"
    assert "capstan_speed" in res.rms_residuals[name]


@pytest.mark.parametrize(
    "kwargs,msg",
    [
        (
            {"fit": ["wire_modulus", "wire_modlus"]},
            "unknown parameter name 'wire_modlus'",
        ),
        ({"fit": []}, "name at least one parameter"),
        (
            {"fit": ["car_damping"], "fixed": {"car_damping": 1.0}},
            "both fitted and fixed",
        ),
        (
            {"fit": ["car_damping"], "bounds": {"car_damping": (600.0, 700.0)}},
            "outside its bounds",
        ),
        (
            {"fit": ["car_damping"], "noise": {"car1_acceleration": -1.0}},
            "must be a standard deviation > 0",
        ),
        ({"fit": ["car_damping"], "input": "wind"}, "input must be one of"),
        (
            {"fit": ["car_damping"], "fixed": {"wire_length_1": 5.0}},
            r"wire_length_1 \(m\) is shorter than the travel",
        ),
        ({"fit": ["car_damping"], "fixed": {"slope_angle": 0.0}}, "wire 2 is slack"),
        (
            {"fit": ["car_damping"], "fixed": {"car_mass": -1.0}},
            "car_mass must be > 0 kg",
        ),
    ],
)
def test_identify_input_errors(truth_runs, kwargs, msg):
    log = bed_logs(truth_runs, seed=0)[0]
    with pytest.raises(df.DifffunInputError, match=msg):
        identify(log, scenario("B_up"), **kwargs)


def test_logs_without_input_or_outputs(truth_runs):
    sol = truth_runs["B_up"]
    only_outputs = synthetic_log(sol, channels=["car1_position"], name="no_input")
    with pytest.raises(
        df.DifffunInputError, match="neither capstan_speed nor capstan_angle"
    ):
        identify(only_outputs, scenario("B_up"), fit=["car_damping"])
    with pytest.raises(df.DifffunInputError, match="no motor_torque column"):
        identify(only_outputs, scenario("B_up"), fit=["car_damping"], input="torque")
    only_input = synthetic_log(sol, channels=["capstan_speed"], name="no_output")
    with pytest.raises(df.DifffunInputError, match="has no output to fit"):
        identify(only_input, scenario("B_up"), fit=["car_damping"])
    with pytest.raises(
        df.DifffunInputError, match="one scenario for all logs or one per"
    ):
        identify([only_input] * 3, [scenario("B_up")] * 2, fit=["car_damping"])


@pytest.mark.parametrize("seed", [100, 101, 102])
def test_intervals_hold_the_truth_for_a_fixed_set_of_seeds(truth_runs, seed):
    """The default-run version of the coverage test below (issue 12 B): for each of
    three fixed noise realisations the fit converges, meets the error targets and
    its 95% interval holds the truth. (Over seeds 100-119 the intervals held it 19 or
    20 times in 20: experiments/results/identify_wire.json.)"""
    res = identify(bed_logs(truth_runs, seed), [scenario(n) for n in EXPERIMENTS],
                   fit=FIT, warn=False)
    assert res.converged, res.message
    for k in FIT:
        lo, hi = res.ci95[k]
        assert lo <= TRUTH[k] <= hi, (seed, k, lo, TRUTH[k], hi)
        assert abs(res.estimates[k] / TRUTH[k] - 1) <= TARGETS[k], (seed, k)


@pytest.mark.slow
def test_confidence_intervals_cover_the_truth_17_of_20_times(truth_runs):
    scen = [scenario(n) for n in EXPERIMENTS]
    covered = dict.fromkeys(FIT, 0)
    for seed in range(100, 120):
        res = identify(bed_logs(truth_runs, seed), scen, fit=FIT, warn=False)
        assert res.converged, (seed, res.message)
        for k in FIT:
            lo, hi = res.ci95[k]
            covered[k] += lo <= TRUTH[k] <= hi
            assert abs(res.estimates[k] / TRUTH[k] - 1) <= TARGETS[k], (seed, k)
    print("coverage of 20:", covered)
    for k in FIT:
        assert covered[k] >= 17, (k, covered)


# --------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------


def _toml(name, *, truth: bool) -> str:
    case, n1, v0 = EXPERIMENTS[name]
    lines = [f'case = "{case}"', "[params]", f"passengers_1 = {n1}"]
    if truth:
        lines += [f"{k} = {TRUTH[k]!r}" for k in FIT]
    lines += [
        "[initial]",
        f"speed = {v0}",
        "[law]",
        'kind = "cycloidal"',
        'on = "capstan"',
        "duration = 6.0",
        "[run]",
        f"duration = {DURATION}",
    ]
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def cli_bed(tmp_path_factory):
    """Logs written by ``difffun simulate --log --noise --seed`` from the plant."""
    root = tmp_path_factory.mktemp("cli_bed")
    noise = ",".join(f"{k}={v}" for k, v in NOISE.items())
    logs, scen = [], []
    for i, name in enumerate(EXPERIMENTS):
        truth_toml = root / f"truth_{name}.toml"
        truth_toml.write_text(_toml(name, truth=True))
        preset_toml = root / f"{name}.toml"
        preset_toml.write_text(_toml(name, truth=False))
        log = root / f"{name}.csv"
        assert (
            main(
                [
                    "simulate",
                    str(truth_toml),
                    "--out",
                    str(root / f"sim_{name}"),
                    "--log",
                    str(log),
                    "--noise",
                    noise,
                    "--seed",
                    str(40 + i),
                ]
            )
            == 0
        )
        logs.append(str(log))
        scen.append(str(preset_toml))
    return root, logs, scen


def test_simulate_writes_a_synthetic_log(cli_bed, truth_runs):
    root, logs, _ = cli_bed
    log = read_log(logs[0])
    assert log.names == tuple(NOISE)
    assert log.t.shape == (2001,) and log.t[-1] == pytest.approx(DURATION)
    noise = log["car1_acceleration"] - np.asarray(truth_runs["B_up"].car1_acceleration)
    assert np.std(noise) == pytest.approx(0.02, rel=0.1)
    # the same seed gives the same log, another seed another one
    again = root / "again.csv"
    args = [
        "simulate",
        str(root / "truth_B_up.toml"),
        "--out",
        str(root / "again"),
        "--log",
        str(again),
        "--noise",
        "car1_acceleration=0.02",
        "--seed",
    ]
    assert main(args + ["40"]) == 0
    first = read_log(again)["car1_acceleration"]
    np.testing.assert_array_equal(first, read_log(again)["car1_acceleration"])
    assert main(args + ["41"]) == 0
    assert not np.array_equal(first, read_log(again)["car1_acceleration"])


def test_cli_identify_end_to_end(cli_bed, tmp_path):
    """The whole CLI run, in a fresh process. Its time goal (<= 20 s) is measured by
    experiments/bench_cli.py, not here."""
    _, logs, scen = cli_bed
    out = tmp_path / "fit"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "difffun",
            "identify",
            *logs,
            "--scenario",
            *scen,
            "--fit",
            ",".join(FIT),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((out / "result.json").read_text())
    assert set(doc["estimates"]) == set(FIT)
    for k in FIT:
        assert abs(doc["estimates"][k] / TRUTH[k] - 1) <= TARGETS[k], k
        lo, hi = doc["ci95"][k]
        se = doc["std_errors"][k]
        assert se > 0
        # The preset (the fit's start) lies outside the 95 % interval. With these logs'
        # seeds the truth of rolling_friction lies 2.1 standard errors off (a 95 %
        # interval misses 1 parameter of 4 about every 5th seed; coverage itself is
        # tested over 20 seeds above), so the truth is asserted within 3 of them.
        est = doc["estimates"][k]
        assert abs(est - TRUTH[k]) <= 3 * se, (k, est, se)
        assert lo <= est - 1.9 * se and est + 1.9 * se <= hi
        assert not lo <= PRESET[k] <= hi, (k, lo, PRESET[k], hi)
    assert np.asarray(doc["correlation"]).shape == (4, 4)
    assert set(doc["rms_residuals"]) == {"B_up", "C_down"}
    assert set(doc["rms_residuals"]["B_up"]) == set(NOISE)
    assert doc["converged"] is True and doc["iterations"] > 0 and doc["wall_time_s"] > 0
    for name in EXPERIMENTS:
        assert (out / f"{name}.png").stat().st_size > 20_000
    assert "wire_modulus" in proc.stdout


def _bad_cli(tmp_path, capsys, args):
    out = tmp_path / "out"
    out.mkdir(exist_ok=True)
    (out / "keep.txt").write_text("untouched")
    code = main(["identify", *args, "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith("difffun"), err
    assert sorted(os.listdir(out)) == ["keep.txt"]
    return err


def test_cli_identify_bad_inputs_exit_2_one_line_nothing_written(
    cli_bed, tmp_path, capsys
):
    _, logs, scen = cli_bed
    good = open(logs[0]).read().splitlines()
    nan_log = tmp_path / "nan.csv"
    cells = good[5].split(",")
    cells[3] = "nan"
    nan_log.write_text("\n".join(good[:5] + [",".join(cells)] + good[6:]) + "\n")
    err = _bad_cli(
        tmp_path, capsys, [str(nan_log), "--scenario", scen[0], "--fit", "car_damping"]
    )
    assert "NaN or inf at row 5 (line 6)" in err
    back = tmp_path / "back.csv"
    back.write_text("\n".join(good[:10] + [good[3]] + good[11:]) + "\n")
    err = _bad_cli(
        tmp_path, capsys, [str(back), "--scenario", scen[0], "--fit", "car_damping"]
    )
    assert "not strictly increasing at row 10" in err
    bad_toml = tmp_path / "bad.toml"
    bad_toml.write_text('case = "B"\n[params]\ncar_mas = 1.0\n')
    err = _bad_cli(
        tmp_path, capsys, [logs[0], "--scenario", str(bad_toml), "--fit", "car_damping"]
    )
    assert "unknown parameter name 'car_mas'" in err
    slack = tmp_path / "slack.toml"
    slack.write_text('case = "B"\n[params]\nslope_angle = 0.0\n')
    err = _bad_cli(
        tmp_path, capsys, [logs[0], "--scenario", str(slack), "--fit", "car_damping"]
    )
    assert "wire 2 is slack" in err
    err = _bad_cli(
        tmp_path,
        capsys,
        [logs[0], "--scenario", scen[0], "--fit", "wire_modulus,wire_dampin"],
    )
    assert "did you mean 'wire_damping'" in err
    err = _bad_cli(
        tmp_path,
        capsys,
        [
            logs[0],
            str(tmp_path / "missing.csv"),
            "--scenario",
            scen[0],
            "--fit",
            "car_damping",
        ],
    )
    assert "not found" in err
    err = _bad_cli(
        tmp_path, capsys, [*logs, "--scenario", *scen, scen[0], "--fit", "car_damping"]
    )
    assert "one scenario for all logs or one per log" in err
    err = _bad_cli(
        tmp_path,
        capsys,
        [
            logs[0],
            "--scenario",
            scen[0],
            "--fit",
            "car_damping",
            "--input",
            "torque",
            "--noise",
            "motor_torq=5",
        ],
    )
    assert "unknown channel 'motor_torq'" in err


def test_cli_simulate_bad_noise_exit_2_nothing_written(cli_bed, tmp_path, capsys):
    root, _, _ = cli_bed
    out = tmp_path / "sim"
    log = tmp_path / "log.csv"
    code = main(
        [
            "simulate",
            str(root / "truth_B_up.toml"),
            "--out",
            str(out),
            "--log",
            str(log),
            "--noise",
            "car1_acceleration=abc",
        ]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "car1_acceleration must be a finite standard deviation" in err
    assert not out.exists() and not log.exists()
    code = main(
        [
            "simulate",
            str(root / "truth_B_up.toml"),
            "--out",
            str(out),
            "--noise",
            "car1_acceleration=0.1",
        ]
    )
    assert code == 2 and "need --log PATH" in capsys.readouterr().err
    assert not out.exists()


def test_identify_honours_the_plant_options_of_the_scenario():
    """A plant with a two-gradient track and a gearbox (the scenario carries both): a
    noise-free log of it gives back the true modulus and car damping from a guess 10%
    off, and the estimates differ from the plain-plant fit of the same log."""
    track = df.TrackProfile.two_gradient(0.2, 0.05, change_at=700.0)
    gear = df.Gearbox(ratio=40.0, efficiency=0.95, motor_inertia=2.0)
    p_true = plant("C_down").replace(track=track, gearbox=gear)
    v0 = EXPERIMENTS["C_down"][2]
    sol = df.simulate(p_true, v0, LAW, duration=DURATION, dt_save=0.01)
    log = synthetic_log(sol, None, name="C_down", channels=(
        "capstan_speed", "car1_acceleration", "car2_acceleration", "motor_torque"))
    fit = ("wire_modulus", "car_damping")
    guess = p_true.replace(wire_modulus=0.9 * p_true.wire_modulus,
                           car_damping=1.1 * p_true.car_damping)
    noise = {"capstan_speed": 1e-4, "car1_acceleration": 1e-3, "car2_acceleration": 1e-3,
             "motor_torque": 10.0}
    scen = df.Scenario(guess, v0, LAW, on="capstan", duration=DURATION)
    res = identify(log, scen, fit=fit, noise=noise, input_correction=None, warn=False)
    for k in fit:
        assert res.estimates[k] / float(getattr(p_true, k)) - 1 == pytest.approx(0, abs=1e-4), k
    plain = df.Scenario(guess.replace(track=None, gearbox=None), v0, LAW, on="capstan",
                        duration=DURATION)
    res_plain = identify(log, plain, fit=fit, noise=noise, input_correction=None, warn=False)
    assert max(abs(res_plain.estimates[k] / float(getattr(p_true, k)) - 1) for k in fit) > 1e-3
