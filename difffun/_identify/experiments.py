"""The experiments of a fit: logs and scenarios as given, the fitted coordinates, each
log's rebuilt input and outputs, and the checks at the starting guess."""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import diffrax
import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._engine.drives import CapstanKinematics, MotorTorque
from .._engine.simulate import check_scenario, simulate
from .._engine.solution import COLUMN_UNITS
from .._engine.solve import SolverOptions, failure_message
from .._errors import DifffunInputError
from .._plant import model
from .._plant.params import (
    _NONNEGATIVE,
    _POSITIVE,
    PARAM_UNITS,
    FunicularParams,
    check_names,
)
from .._scenario import Scenario, load_scenario
from .logs import (
    CHANNELS,
    Log,
    SmoothedTorque,
    SmoothingSplineLaw,
    noise_estimate,
    read_log,
    smoothing_spline,
)
from .residuals import _Data, _phys, _Structure
from .windows import _add_windows

#: The ways a log can drive the model.
INPUTS = ("capstan", "torque")

# Channels whose origin in a log is arbitrary: compared up to a constant offset.
_OFFSET_CHANNELS = ("capstan_angle", "car1_position", "car2_position")
# Channels that are (or are rebuilt with) the input in each mode: not fitted.
_INPUT_CHANNELS = {
    "capstan": ("capstan_angle", "capstan_speed", "capstan_acceleration"),
    "torque": ("motor_torque",),
}


def _as_log(item, i) -> Log:
    if isinstance(item, Log):
        return item
    if isinstance(item, str | os.PathLike):
        return read_log(item)
    raise DifffunInputError(
        f"logs[{i}] must be a difffun Log or a CSV path; got {type(item).__name__}"
    )


def _as_scenario(item, i):
    """(params, initial speed or None, options) of a scenario-like argument."""
    if isinstance(item, str | os.PathLike):
        item = load_scenario(item)
    if isinstance(item, Scenario):
        return item.params, float(item.initial_speed), item.options
    if isinstance(item, FunicularParams):
        return item, None, SolverOptions()
    raise DifffunInputError(
        f"scenarios[{i}] must be a difffun Scenario, FunicularParams or a TOML path; "
        f"got {type(item).__name__}"
    )


def _initial_speed(log: Log, radius: float, scenario_v0, smoothing):
    """(value, is a capstan rate to scale by R) for the torque mode."""
    for name in ("capstan_speed", "car1_speed", "car2_speed"):
        if name in log:
            fit = smoothing_spline(log.t, log[name], smoothing, label=name)
            v = float(fit(0.0))
            return (v, True) if name == "capstan_speed" else (v, False)
    for name in ("capstan_angle", "car1_position", "car2_position"):
        if name in log:
            fit = smoothing_spline(log.t, log[name], smoothing, label=name)
            v = float(fit(0.0, 1))
            return (v, True) if name == "capstan_angle" else (v, False)
    if scenario_v0 is None:
        raise DifffunInputError(
            f"log {log.name!r} has no speed or position column to take the initial "
            "speed from, and no scenario initial speed was given"
        )
    return float(scenario_v0), False


def _noise_table(noise, n_exp, names):
    if noise is None:
        return [{} for _ in range(n_exp)]
    if isinstance(noise, Mapping):
        tables = [dict(noise) for _ in range(n_exp)]
    else:
        tables = [dict(x or {}) for x in noise]
        if len(tables) != n_exp:
            raise DifffunInputError(
                f"noise: give one dict for all experiments or one per experiment "
                f"({n_exp}); got {len(tables)}"
            )
    for k, table in enumerate(tables):
        for c, v in table.items():
            if c not in CHANNELS:
                raise DifffunInputError(f"noise: unknown channel {c!r} ({names[k]})")
            v = _num(f"noise: {c}", v)
            if not v > 0:
                raise DifffunInputError(
                    f"noise: {c} must be a standard deviation > 0 {COLUMN_UNITS[c]}; "
                    f"got {v!r}"
                )
            table[c] = v
    return tables


def _num(what: str, value) -> float:
    """A finite float, or a clear error naming ``what``."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        out = math.nan
    if not math.isfinite(out):
        raise DifffunInputError(f"{what} must be a finite number; got {value!r}")
    return out


def _transform(name, value, bound):
    """(log coordinates?, affine scale) for one fitted parameter."""
    lo, hi = bound
    positive = name in _POSITIVE or name in _NONNEGATIVE
    if value > 0 and (positive or lo >= 0):
        return True, 1.0
    if value != 0:
        return False, abs(value)
    if math.isfinite(lo) and math.isfinite(hi):
        return False, hi - lo
    return False, 1.0


def _explain_failed_start(meta) -> None:
    """Raise a clear error for an experiment that cannot run at the guess."""
    for m in meta:
        if m["check"] is None:  # a later window of a long log: its first one checks
            continue
        p, v0, drive, duration = m["check"]
        sol = simulate(p, v0, drive, duration=duration, dt_save=duration, throw=False)
        if not bool(sol.ok):
            raise DifffunInputError(
                f"experiment {m['name']!r} cannot be simulated at the starting guess: "
                + failure_message(sol.result)
            )
    raise DifffunInputError("the model cannot be run at the starting guess")


_statics = eqx.filter_jit(model.initial_statics)


def _check_start(p: FunicularParams, v0, drive, duration, travel, name) -> None:
    """The checks of :func:`difffun.check_scenario` before anything big is compiled:
    values in NumPy, the statics in one small compiled function (eager JAX ops would
    each compile on first use). On a failure, check_scenario gives the message."""

    def fail():
        try:
            check_scenario(p, v0, drive, duration)
        except DifffunInputError as e:
            raise DifffunInputError(
                f"experiment {name!r} at the starting guess: {e}"
            ) from None

    values = {k: float(getattr(p, k)) for k in p.field_names()}
    if (
        any(not math.isfinite(v) for v in values.values())
        or any(values[k] <= 0 for k in _POSITIVE)
        or any(values[k] < 0 for k in _NONNEGATIVE)
        or abs(values["slope_angle"]) >= math.pi / 2
        or not math.isfinite(v0)
    ):
        fail()
    st = _statics(p, jnp.asarray(v0, dtype=float))
    lo, hi = travel
    problems = []
    if not float(st.tension1) > 0:
        problems.append("wire 1 is slack at t = 0 (T1(0) <= 0 N)")
    if not float(st.tension2) > 0:
        problems.append("wire 2 is slack at t = 0 (T2(0) <= 0 N)")
    if not values["wire_length_1"] > hi:
        problems.append("wire_length_1 (m) is shorter than the logged travel of car 1")
    if not values["wire_length_2"] > -lo:
        problems.append("wire_length_2 (m) is shorter than the logged travel of car 2")
    if problems:
        fail()
        raise DifffunInputError(
            f"experiment {name!r} at the starting guess: {problems[0]}"
        )


class _Coordinates(NamedTuple):
    """The fitted parameters' coordinates: log(p/p₀) or (p − p₀)/scale, and bounds."""

    fit: tuple
    guess: dict
    logscale: tuple
    ref: list
    scale: list
    lower: list
    upper: list

    def phys(self, theta) -> dict:
        return _phys(
            theta[: len(self.fit)], self.ref, self.scale, self.logscale, self.fit
        )


def _check_options(input, input_correction, window) -> None:
    if input not in INPUTS:
        raise DifffunInputError(
            f"input must be one of {', '.join(INPUTS)}; got {input!r}"
        )
    if input_correction is not None and not (
        isinstance(input_correction, int | float) and input_correction > 0
    ):
        raise DifffunInputError(
            "input_correction must be a knot spacing > 0 s, or None; got "
            f"{input_correction!r}"
        )
    if window is not None and not (
        isinstance(window, int | float)
        and not isinstance(window, bool)
        and math.isfinite(window)
        and window > 0
    ):
        raise DifffunInputError(
            f"window must be a length > 0 s, or None; got {window!r}"
        )


def _logs_and_scenarios(logs, scenarios):
    """(logs, per log (params, initial speed or None, options), unique names)."""
    if isinstance(logs, Log | str | os.PathLike):
        logs = [logs]
    logs = [_as_log(x, i) for i, x in enumerate(logs)]
    if not logs:
        raise DifffunInputError("identify needs at least one log")
    if not isinstance(scenarios, Sequence) or isinstance(scenarios, str):
        scenarios = [scenarios]
    scen = [_as_scenario(x, i) for i, x in enumerate(scenarios)]
    if len(scen) == 1:
        scen = scen * len(logs)
    if len(scen) != len(logs):
        raise DifffunInputError(
            f"give one scenario for all logs or one per log: {len(logs)} logs, "
            f"{len(scenarios)} scenarios"
        )
    names = []
    for log in logs:
        name, k = log.name, 2
        while name in names:
            name, k = f"{log.name}_{k}", k + 1
        names.append(name)
    return logs, scen, names


def _check_parameters(fit, fixed, initial, bounds, starts):
    fit = tuple(fit)
    if not fit:
        raise DifffunInputError("fit: name at least one parameter to identify")
    check_names(fit, "parameter")
    if len(set(fit)) != len(fit):
        raise DifffunInputError("fit: a parameter is named twice")
    fixed = dict(fixed or {})
    check_names(fixed, "parameter")
    both = set(fixed) & set(fit)
    if both:
        raise DifffunInputError(f"{sorted(both)[0]!r} is both fitted and fixed")
    initial = dict(initial or {})
    check_names(initial, "parameter")
    for k in initial:
        if k not in fit:
            raise DifffunInputError(f"initial: {k!r} is not a fitted parameter")
    bounds = dict(bounds or {})
    check_names(bounds, "parameter")
    for k in bounds:
        if k not in fit:
            raise DifffunInputError(f"bounds: {k!r} is not a fitted parameter")
    if not (isinstance(starts, int) and starts >= 1):
        raise DifffunInputError("starts must be an integer >= 1")
    return fit, fixed, initial, bounds


def _coordinates(fit, scen, fixed, initial, bounds):
    """(parameters per experiment, the coordinates of the fit from the guess)."""
    fixed = {k: _num(f"fixed: {k}", v) for k, v in fixed.items()}
    params_list = [p.replace(**fixed) for p, _, _ in scen]
    guess = {
        k: _num(f"initial: {k}", initial.get(k, getattr(params_list[0], k)))
        for k in fit
    }
    lower, upper, logscale, ref, scale = [], [], [], [], []
    for k in fit:
        bound = bounds.get(k, (None, None))
        if not (isinstance(bound, Sequence) and len(bound) == 2):
            raise DifffunInputError(f"bounds: {k} needs (low, high); got {bound!r}")
        lo, hi = bound
        lo = -math.inf if lo is None else float(_num(f"bounds: {k} low", lo))
        hi = math.inf if hi is None else float(_num(f"bounds: {k} high", hi))
        if not lo < hi:
            raise DifffunInputError(f"bounds: {k} needs low < high; got ({lo}, {hi})")
        if not lo <= guess[k] <= hi:
            raise DifffunInputError(
                f"the starting value of {k} ({guess[k]:g} {PARAM_UNITS[k]}) is outside "
                f"its bounds ({lo:g}, {hi:g})"
            )
        is_log, sc = _transform(k, guess[k], (lo, hi))
        logscale.append(is_log)
        ref.append(guess[k])
        scale.append(sc)
        if is_log:
            lower.append(math.log(lo / guess[k]) if lo > 0 else -math.inf)
            upper.append(math.log(hi / guess[k]) if math.isfinite(hi) else math.inf)
        else:
            lower.append((lo - guess[k]) / sc)
            upper.append((hi - guess[k]) / sc)
    coords = _Coordinates(fit, guess, tuple(logscale), ref, scale, lower, upper)
    return params_list, coords


def _rebuild_input(log, input, radius, smoothing, correction, v0_scen):
    """(source channel, drive, input holder, spline fit, v0, v0 is a rate)."""
    if input == "capstan":
        src = next((c for c in ("capstan_speed", "capstan_angle") if c in log), None)
        if src is None:
            raise DifffunInputError(
                f"log {log.name!r} has neither capstan_speed nor capstan_angle: "
                "the capstan input cannot be rebuilt; log one of them, or use the "
                "motor torque as the input (input='torque', --input torque)"
            )
        build = (
            SmoothingSplineLaw.from_speed
            if src == "capstan_speed"
            else SmoothingSplineLaw.from_angle
        )
        law, sfit = build(log.t, log[src], radius, smoothing, correction)
        # Θ̇(0) of the smoothed input (the correction starts at zero); in the fit the
        # initial speed follows the corrected law (see residuals._model_of).
        v0 = float(sfit(0.0)) if src == "capstan_speed" else float(sfit(0.0, 1))
        return src, CapstanKinematics(law), law, sfit, v0, True
    if "motor_torque" not in log:
        raise DifffunInputError(
            f"log {log.name!r} has no motor_torque column: the torque input "
            "cannot be rebuilt; log it, or use the capstan motion as the input "
            "(input='capstan', --input capstan)"
        )
    src = "motor_torque"
    torque, sfit = SmoothedTorque.from_samples(log.t, log[src], smoothing, correction)
    v0, v0_is_rate = _initial_speed(log, radius, v0_scen, smoothing)
    return src, MotorTorque(torque), torque, sfit, v0, v0_is_rate


def _outputs(log, input, input_correction, src, noise_table):
    """(fitted channels, σ (1 where estimated), which σ are estimated, correction
    unit: the input's noise level)."""
    inputs = () if input_correction is not None else _INPUT_CHANNELS[input]
    channels = tuple(c for c in log.names if c not in inputs)
    if not channels or channels == (src,):
        raise DifffunInputError(
            f"log {log.name!r} has no output to fit: besides the input ({src}) it "
            "must log at least one of "
            + ", ".join(c for c in CHANNELS if c not in _INPUT_CHANNELS[input])
        )
    sigma = np.array([noise_table.get(c, math.nan) for c in channels])
    estimated = ~np.isfinite(sigma)
    sigma = np.where(estimated, 1.0, sigma)
    # Correction coordinates in units of the input's noise level.
    if src in noise_table:
        corr_unit = noise_table[src]
    else:
        spread = float(np.std(log[src])) or 1.0
        corr_unit = max(noise_estimate(log.t, log[src]), 1e-6 * spread)
    if src == "capstan_angle":
        corr_unit = corr_unit / max(float(np.mean(np.diff(log.t))), 1e-12)
    return channels, sigma, estimated, corr_unit


class _Setup(NamedTuple):
    """What the loop over logs builds: per experiment its arrays, structure and
    bookkeeping, and the outputs at θ = 0 already computed (windows)."""

    data: list
    structs: list
    meta: list
    at_zero: dict


def _experiments(logs, scen, params_list, names, noise_tables, coords, how):
    """Every experiment: rebuild each log's input, pick its outputs, check the
    scenario at the guess, and cut a long log into windows. ``how``: input,
    smoothing, input_correction, window, options."""
    setup = _Setup([], [], [], {})
    for k, (log, p, (_, v0_scen, opts), ename) in enumerate(
        zip(logs, params_list, scen, names, strict=True)
    ):
        _experiment(
            setup, k, log, p, v0_scen, opts, ename, noise_tables[k], coords, how
        )
    return setup


def _experiment(setup, k, log, p, v0_scen, opts, ename, noise_table, coords, how):
    input, correction, window = how["input"], how["input_correction"], how["window"]
    opts = how["options"] or opts
    opts = dataclasses.replace(opts, adjoint=diffrax.ForwardMode())
    p_guess = p.replace(**coords.guess)
    radius = float(p_guess.capstan_radius)
    n_win = 1 if window is None else max(1, int(log.duration // window))
    if n_win < 3:
        n_win = 1  # up to 3 windows long: fitted whole, as one experiment
    # Windows carry their own correction; the whole log's input has none (its
    # basis would be (samples × duration/spacing), gigabytes for an hour).
    whole_corr = correction if n_win == 1 else None
    src, drive, holder, sfit, v0, v0_is_rate = _rebuild_input(
        log, input, radius, how["smoothing"], whole_corr, v0_scen
    )
    channels, sigma, estimated, corr_unit = _outputs(
        log, input, correction, src, noise_table
    )
    base, basis = holder.samples(log.t)
    rim = radius * base[0] if input == "capstan" else np.zeros(1)
    v0_speed = v0 * radius if v0_is_rate else v0
    travel = (float(rim.min()), float(rim.max()))
    _check_start(p_guess, v0_speed, drive, log.duration, travel, ename)
    offsets = tuple(c in _OFFSET_CHANNELS for c in channels)
    struct = _Structure(
        fit=coords.fit,
        logscale=coords.logscale,
        channels=channels,
        offsets=offsets,
        mode=input,
        v0_is_rate=v0_is_rate,
        options=opts,
    )
    smoothing_meta = {
        "input": src,
        "lam": sfit.lam,
        "residual_rms": sfit.residual_rms,
        "effective_dof": sfit.effective_dof,
        "correction_knot_spacing_s": correction,
        "correction_terms": holder.n_correction,
    }
    common = {
        "name": ename,
        "group": k,
        "channels": channels,
        "sigma": sigma,
        "estimated": estimated,
        "offsets": offsets,
        "spread": np.array([float(np.std(log[c])) or 1.0 for c in channels]),
        "corr_unit": corr_unit,
    }
    check = (p_guess, v0_speed, drive, log.duration)
    known = {
        "params": p_guess,
        "v0": v0,
        "corr_unit": corr_unit,
        "radius": radius,
        "channels": channels,
        "ref": coords.ref,
        "scale": coords.scale,
        "n_fit": len(coords.fit),
    }
    if n_win == 1:
        _whole_log(
            setup,
            log,
            drive,
            holder,
            base,
            basis,
            struct,
            common,
            check,
            smoothing_meta,
            known,
        )
    else:
        _add_windows(
            setup.at_zero,
            setup.data,
            setup.structs,
            setup.meta,
            log,
            holder,
            input,
            n_win,
            correction,
            struct,
            common,
            check,
            smoothing_meta,
            known,
        )


def _whole_log(
    setup, log, drive, holder, base, basis, struct, common, check, smoothing_meta, known
):
    """One experiment for the whole log."""
    setup.data.append(
        _Data(
            params=known["params"],
            drive=drive,
            v0=jnp.asarray(known["v0"], dtype=float),
            corr_scale=jnp.asarray(known["corr_unit"], dtype=float),
            ts=jnp.asarray(log.t),
            input_base=jnp.asarray(base),
            input_corr=jnp.asarray(basis),
            measured=jnp.asarray(np.stack([log[c] for c in known["channels"]])),
            ref=jnp.asarray(known["ref"], dtype=float),
            scale=jnp.asarray(known["scale"], dtype=float),
        )
    )
    setup.structs.append(struct)
    n = log.t.shape[0]
    setup.meta.append(
        {
            **common,
            "dof": np.array(
                [n - (1 if o else 0) for o in common["offsets"]], dtype=float
            ),
            "n": n,
            "n_corr": holder.n_correction,
            "n_input_corr": holder.n_correction,
            "window": None,
            "check": check,
            "smoothing": smoothing_meta,
        }
    )


def _layout(meta, coords):
    """(blocks of each experiment's nuisance coordinates in θ, number of unknowns,
    lower and upper bounds of θ, residual degrees of freedom)."""
    n_fit = len(coords.fit)
    blocks, at = [], n_fit
    for m in meta:
        blocks.append((at, at + m["n_corr"]))
        at += m["n_corr"]
    n_theta = at
    lower = np.array(coords.lower + [-math.inf] * (n_theta - n_fit))
    upper = np.array(coords.upper + [math.inf] * (n_theta - n_fit))
    n_res = sum(m["n"] * len(m["channels"]) for m in meta)
    n_dof = n_res - n_theta - sum(sum(m["offsets"]) for m in meta)
    if n_dof < 1:
        raise DifffunInputError(
            f"too few samples: {n_res} residuals for {n_theta} unknowns; log longer or "
            "more channels, or use a coarser input correction"
        )
    return blocks, n_theta, lower, upper, n_dof
