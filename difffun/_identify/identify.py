"""Grey-box parameter identification from measured logs (MATLAB's ``nlgreyest``, with
the exact Jacobian through the ODE solver).

The model is the funicular of model.md, driven by the input rebuilt from each log
(:mod:`difffun._logs`): by default the logged capstan motion as prescribed capstan
kinematics, or the logged motor torque on the full three-body system. Every other
logged column is an output. The weighted output residuals of all experiments are
minimised together by Levenberg–Marquardt, with the Jacobian from forward-mode
differentiation through diffrax (``diffrax.ForwardMode``: one tangent per fitted
parameter, exact for the discretised solve).

Reference for the statistics: Bates & Watts, *Nonlinear Regression Analysis and Its
Applications* (1988), ch. 2 (Gauss–Newton covariance, linearised confidence intervals).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
import warnings
from collections.abc import Mapping, Sequence

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._plant import model
from .._engine.drives import CapstanKinematics, MotorTorque
from .._errors import DifffunInputError
from .._laws import AbstractMotionLaw, Kinematics
from .logs import (
    CHANNELS,
    Log,
    SmoothedTorque,
    SmoothingSplineLaw,
    noise_estimate,
    read_log,
    smoothing_spline,
)
from .._plant.params import _NONNEGATIVE, _POSITIVE, PARAM_UNITS, FunicularParams, check_names
from .._engine.solution import COLUMN_UNITS
from .._engine.solve import SolverOptions, integrate

__all__ = [
    "identify",
    "IdentificationResult",
    "IdentifiabilityWarning",
    "plot_identification",
    "INPUTS",
]

#: The ways a log can drive the model.
INPUTS = ("capstan", "torque")

# Channels whose origin in a log is arbitrary: compared up to a constant offset.
_OFFSET_CHANNELS = ("capstan_angle", "car1_position", "car2_position")
# Channels that are (or are rebuilt with) the input in each mode: not fitted.
_INPUT_CHANNELS = {
    "capstan": ("capstan_angle", "capstan_speed", "capstan_acceleration"),
    "torque": ("motor_torque",),
}
_Z95 = 1.959963984540054
#: Identifiability threshold on the condition number of the scaled information matrix.
CONDITION_LIMIT = 1e6
#: Beyond this condition number (of the unit-diagonal marginal information matrix)
#: the information matrix is taken as singular: the float64 rounding of JᵀJ (about
#: 1e-16 relative) no longer separates a small eigenvalue from zero.
SINGULAR_LIMIT = 1e12


class IdentifiabilityWarning(UserWarning):
    """The information matrix is ill-conditioned: some fitted parameters (or
    combinations) are not determined by the logs."""


# --------------------------------------------------------------------------------------
# One experiment, as the compiled residual function sees it
# --------------------------------------------------------------------------------------


class _Data(eqx.Module):
    """The arrays of one experiment (all dynamic: new values never retrace)."""

    params: FunicularParams  # known values; fitted fields are overwritten
    drive: CapstanKinematics | MotorTorque
    v0: jax.Array  # torque input: initial speed (m/s), or Θ̇(0) (rad/s) if v0_is_rate
    corr_scale: jax.Array  # unit of the input-correction coordinates (rad/s or N m)
    ts: jax.Array
    input_base: jax.Array  # the smoothed input at ts: (3, n) Θ, Θ̇, Θ̈, or (1, n) M
    input_corr: jax.Array  # its correction basis at ts: (3 or 1, n, K)
    measured: jax.Array  # (channels, samples)
    ref: jax.Array  # (fitted,) reference values of the transform
    scale: jax.Array  # (fitted,) affine scales (unused for log-transformed)
    # Windows of a long log (see identify's ``window``): which samples count, the
    # start state (fitted: reference + scale·coordinates) and the log's start speed
    # (rate if v0_is_rate or in capstan mode) that fixes the static elongations.
    weight: jax.Array | None = None
    y0_ref: jax.Array | None = None
    y0_scale: jax.Array | None = None
    v0_statics: jax.Array | None = None


class _Structure(eqx.Module):
    """What fixes the compiled shapes and code (all static)."""

    fit: tuple = eqx.field(static=True)
    logscale: tuple = eqx.field(static=True)
    channels: tuple = eqx.field(static=True)
    offsets: tuple = eqx.field(static=True)
    mode: str = eqx.field(static=True)
    v0_is_rate: bool = eqx.field(static=True)
    options: SolverOptions = eqx.field(static=True)
    free_start: bool = eqx.field(static=True, default=False)
    masked: bool = eqx.field(static=True, default=False)


def _values(theta, ref, scale, logscale):
    """Fitted parameter values from the optimiser's coordinates."""
    out = []
    for i, is_log in enumerate(logscale):
        out.append(
            ref[i] * jnp.exp(theta[i]) if is_log else ref[i] + scale[i] * theta[i]
        )
    return out


def _model_of(theta, data: _Data, s: _Structure):
    """Parameters, drive, v0 and input correction at θ = (physical, correction)."""
    n = len(s.fit)
    k = data.input_corr.shape[-1]
    vals = _values(theta[:n], data.ref, data.scale, s.logscale)
    p = data.params.replace(**dict(zip(s.fit, vals, strict=True)))
    corr = data.corr_scale * theta[n : n + k]
    if s.mode == "capstan":
        law = eqx.tree_at(
            lambda w: (w.radius, w.corr), data.drive.law, (p.capstan_radius, corr)
        )
        drive = CapstanKinematics(law)
        v0 = p.capstan_radius * law.angle(0.0, 1)
    else:
        torque = eqx.tree_at(lambda f: f.corr, data.drive.torque, corr)
        drive = MotorTorque(torque, data.drive.stop_time)
        v0 = data.v0 * p.capstan_radius if s.v0_is_rate else data.v0
    return p, drive, v0, corr


def _signals(m, radius):
    """The logged channels of a drive's :class:`~difffun._engine.drives.Motion`."""
    return {
        "capstan_angle": m.s / radius,
        "capstan_speed": m.vs / radius,
        "capstan_acceleration": m.acc_s / radius,
        "car1_position": m.x1,
        "car1_speed": m.v1,
        "car1_acceleration": m.a1,
        "car2_position": m.x2,
        "car2_speed": m.v2,
        "car2_acceleration": m.a2,
        "wire1_tension": m.tension1,
        "wire2_tension": m.tension2,
        "motor_torque": m.torque,
    }


class _HeldRim(AbstractMotionLaw):
    """The capstan input at one log sample as a law (Θ, Θ̇, Θ̈ held, rad, rad/s,
    rad/s²), so that CapstanKinematics.motion gives the outputs there."""

    angle: jax.Array
    radius: jax.Array

    def profile(self, t, v0):
        z = jnp.zeros_like(t)
        r = self.radius
        a = self.angle
        return Kinematics(r * a[0] + z, r * a[1] + z, r * a[2] + z, z)

    def end_time(self, v0):
        return jnp.zeros(())

    def breakpoints(self, v0):
        return jnp.zeros((0,))


class _HeldTorque(eqx.Module):
    """The motor torque at one log sample (N m), held, for MotorTorque.motion."""

    value: jax.Array

    def __call__(self, t, state=None, params=None):
        return self.value


def _observe(p, st, mode, ys, inp):
    """Every signal at the log times from the saved states ``ys`` and the input's
    samples ``inp`` there ((3, n) Θ, Θ̇, Θ̈, or (1, n) M): the drives' own
    ``motion`` (no model formula is written here), fed the input held at each
    sample. Feeding them the spline drive instead gives the same values (to 1e-11)
    and run time, but its compiled graph evaluates the spline and its correction
    under the Jacobian's tangents: about 5 s more compilation per fit of a
    windowed 60 s log (2 cores)."""

    def one(y, u):
        if mode == "capstan":
            drive = CapstanKinematics(_HeldRim(u, p.capstan_radius))
        else:
            drive = MotorTorque(_HeldTorque(u[0]))
        return drive.motion(jnp.zeros(()), y, p, st, jnp.zeros(()))

    return _signals(jax.vmap(one)(ys, inp.T), p.capstan_radius)


def _start(theta, data: _Data, s: _Structure, p, drive, v0):
    """Statics and initial state: steady motion at v0, or (a window of a long log)
    the fitted start state, with the statics of the log's own start."""
    if not s.free_start:
        st = model.initial_statics(p, v0)
        return st, drive.initial_state(p, st, v0)
    rate = s.mode == "capstan" or s.v0_is_rate
    v_log = data.v0_statics * p.capstan_radius if rate else data.v0_statics
    st = model.initial_statics(p, v_log)
    k = data.input_corr.shape[-1]
    y0 = data.y0_ref + data.y0_scale * theta[len(s.fit) + k :]
    return st, y0


def _solve(theta, data: _Data, s: _Structure):
    p, drive, v0, corr = _model_of(theta, data, s)
    st, y0 = _start(theta, data, s, p, drive, v0)

    def field(t, y, args):
        return drive.vector_field(t, y, p, st, v0)

    ts = data.ts
    sol = integrate(field, y0, ts[0], ts[-1], ts, options=s.options)
    return p, st, corr, sol


def _predict(theta, data: _Data, s: _Structure):
    """The model's channels (channels, n) at the log times, and whether it ran."""
    p, st, corr, sol = _solve(theta, data, s)
    inp = data.input_base + data.input_corr @ corr
    sig = _observe(p, st, s.mode, sol.ys, inp)
    pred = jnp.stack([sig[c] for c in s.channels])
    ok = (
        (sol.result == diffrax.RESULTS.successful)
        & (st.tension1 > 0)
        & (st.tension2 > 0)
        & jnp.all(jnp.isfinite(pred))
    )
    return pred, ok, sol.ys


def _residual_parts(theta, data: _Data, s: _Structure):
    pred, ok, ys = _predict(theta, data, s)
    r = pred - data.measured
    mask = jnp.asarray(s.offsets, dtype=bool)[:, None]
    # Profile out the arbitrary origin of position channels (exact: it is linear).
    if s.masked:  # a window: only its own samples count (the first is the last one's)
        w = data.weight[None, :]
        mean = jnp.sum(w * r, axis=1, keepdims=True) / jnp.sum(w)
        r = w * jnp.where(mask, r - mean, r)
    else:
        r = jnp.where(mask, r - jnp.mean(r, axis=1, keepdims=True), r)
    r = jnp.where(ok, r, 0.0)
    return r, (r, ok, pred, ys)


@eqx.filter_jit
def _residuals_and_jacobian(theta, data: _Data, s: _Structure):
    """Residuals r_c (SI units, per channel), and per channel the Gauss–Newton pieces
    J_cᵀr_c and J_cᵀJ_c of the exact Jacobian (forward mode: one tangent per
    coordinate), validity, prediction. Weights are applied outside, so re-estimating
    a noise level needs no new solve."""
    jac, (r, ok, pred, ys) = jax.jacfwd(
        lambda th: _residual_parts(th, data, s), has_aux=True
    )(theta)
    jac = jnp.where(ok, jac, 0.0)
    grad = jnp.einsum("cnp,cn->cp", jac, r)
    info = jnp.einsum("cnp,cnq->cpq", jac, jac)
    return r, grad, info, ok, pred, ys


# --------------------------------------------------------------------------------------
# The result
# --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, eq=False)
class IdentificationResult:
    """What :func:`identify` found.

    Attributes:
        names: the fitted parameters, in order.
        estimates: name -> estimate (SI units).
        std_errors: name -> standard error (linearised, from the Gauss–Newton
            covariance; scaled by the residual variance when any noise level was
            estimated).
        ci95: name -> (low, high), the 95% confidence interval. For a parameter fitted
            in log coordinates it is exp(log p̂ ± 1.96 se_log), so it stays positive.
        correlation: correlation matrix of the estimates (same order as ``names``).
        covariance: covariance matrix of the estimates, SI units.
        rms_residuals: experiment -> channel -> RMS of fitted − measured (SI units).
        noise: experiment -> channel -> the standard deviation that weighted the
            channel (given, or estimated from the residuals).
        noise_estimated: whether any channel's noise was estimated.
        converged: whether the optimiser met its convergence test.
        iterations: Levenberg–Marquardt iterations (trial steps, over every start).
        wall_time_s: time of the whole fit, s (compilation included).
        objective: the minimised negative log-likelihood (up to a constant):
            ‖r‖²/(2σ²) per channel of given σ, (dof/2)·log(‖r‖²) per channel whose σ
            is estimated (profiled out).
        condition_number: of the information matrix scaled to unit diagonal.
        warnings: identifiability and convergence warnings, as sentences.
        message: why the optimiser stopped.
        initial: name -> starting guess.
        experiments: experiment names (from the logs).
        params: per experiment, its parameters with the estimates in.
        fits: per experiment, ``{"t": times, channel: (measured, fitted)}`` (fitted
            position channels include their profiled offset).
        input_smoothing: per experiment, how the input was rebuilt (channel, λ, RMS
            of spline − samples, effective degrees of freedom).
        starts: per start, its starting values, estimate, final objective and
            whether it converged.
        singular: whether the (marginal) information matrix of the fitted parameters
            is singular (a zero diagonal, or a condition number above
            ``SINGULAR_LIMIT``): some direction is not determined by the logs.
        unidentifiable: the parameters with a component in such a direction: their
            standard errors are ``inf``, their intervals unbounded and their
            correlations NaN (no finite pseudo-inverse value is reported).
        nan_correlations: the pairs (a, b) whose correlation is undefined (NaN in
            ``correlation``, null in JSON).
    """

    names: tuple
    estimates: dict
    std_errors: dict
    ci95: dict
    correlation: np.ndarray
    covariance: np.ndarray
    rms_residuals: dict
    noise: dict
    noise_estimated: bool
    converged: bool
    iterations: int
    wall_time_s: float
    objective: float
    condition_number: float
    warnings: tuple
    message: str
    initial: dict
    experiments: tuple
    params: tuple
    fits: tuple
    input_smoothing: dict
    starts: tuple
    singular: bool = False
    unidentifiable: tuple = ()
    nan_correlations: tuple = ()

    def to_json(self) -> dict:
        """The JSON document of ``difffun identify`` (result.json)."""
        return {
            "estimates": dict(self.estimates),
            "std_errors": dict(self.std_errors),
            "ci95": {k: list(v) for k, v in self.ci95.items()},
            "correlation": np.asarray(self.correlation).tolist(),
            "rms_residuals": self.rms_residuals,
            "converged": bool(self.converged),
            "iterations": int(self.iterations),
            "wall_time_s": float(self.wall_time_s),
            "names": list(self.names),
            "initial": dict(self.initial),
            "noise": self.noise,
            "noise_estimated": bool(self.noise_estimated),
            "objective": float(self.objective),
            "condition_number": float(self.condition_number),
            "warnings": list(self.warnings),
            "message": self.message,
            "input_smoothing": self.input_smoothing,
            "starts": list(self.starts),
            "singular": bool(self.singular),
            "unidentifiable": list(self.unidentifiable),
            "nan_correlations": [list(p) for p in self.nan_correlations],
            "units": {k: PARAM_UNITS[k] for k in self.names},
        }

    def summary(self) -> str:
        """A small table: estimate, standard error and 95% interval per parameter."""
        lines = [
            f"{'parameter':20s} {'estimate':>13s} {'std error':>11s}   95% interval"
        ]
        for k in self.names:
            lo, hi = self.ci95[k]
            lines.append(
                f"{k:20s} {self.estimates[k]:13.6g} {self.std_errors[k]:11.3g}   "
                f"[{lo:.6g}, {hi:.6g}] {PARAM_UNITS[k]}"
            )
        state = "converged" if self.converged else "NOT CONVERGED"
        lines.append(
            f"{state} after {self.iterations} iterations in {self.wall_time_s:.2f} s "
            f"({self.message})"
        )
        lines.extend(f"warning: {w}" for w in self.warnings)
        return "\n".join(lines)


# --------------------------------------------------------------------------------------
# Setting the problem up
# --------------------------------------------------------------------------------------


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
    from .._scenario import Scenario, load_scenario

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


# --------------------------------------------------------------------------------------
# Levenberg–Marquardt
# --------------------------------------------------------------------------------------


class _Evaluator:
    """Every experiment at the joint θ = (shared physical coordinates, experiment 1's
    input correction, experiment 2's, ...). Experiment i depends on the physical block
    and on its own correction only.

    Returns a state ``(r, grad, info, ok, preds)`` with, per experiment, the
    per-channel residuals (channels, n), gradients (channels, P_i) and information
    (channels, P_i, P_i).
    """

    def __init__(self, data, structs, n_fit, blocks):
        self.data = data
        self.structs = structs
        self.n_fit = n_fit
        self.blocks = blocks  # per experiment: (start, stop) of its correction in θ
        # Outputs at θ = 0 computed while the experiments were set up (the windows
        # of a long log, whose start states chain): used once, by the first call.
        self.at_zero = {}
        self.last = None  # (θ, state) of the latest call: a repeated θ is not re-run

    def indices(self, i):
        a, b = self.blocks[i]
        return np.r_[0 : self.n_fit, a:b]

    def __call__(self, theta):
        # Dispatch every experiment before reading any result back: JAX runs them
        # asynchronously, so independent experiments can overlap on the cores.
        theta = np.asarray(theta, dtype=float)
        if self.last is not None and np.array_equal(self.last[0], theta):
            return self.last[1]
        zero = not np.any(theta)
        pending = [
            self.at_zero[i]
            if zero and i in self.at_zero
            else _residuals_and_jacobian(
                jnp.asarray(theta[self.indices(i)], dtype=float), d, s
            )
            for i, (d, s) in enumerate(zip(self.data, self.structs, strict=True))
        ]
        self.at_zero = {}
        out = {"r": [], "grad": [], "info": [], "pred": []}
        ok = True
        for r, g, h, ok_i, pred, _ in pending:
            for key, val in (("r", r), ("grad", g), ("info", h), ("pred", pred)):
                out[key].append(np.asarray(val))
            ok = ok and bool(ok_i) and bool(np.all(np.isfinite(out["r"][-1])))
        out["ok"] = ok
        self.last = (theta.copy(), out)
        return out


class _Objective:
    """The negative log-likelihood, with each estimated noise level profiled out.

    A channel with a given σ contributes ‖r‖²/(2σ²); a channel whose σ is estimated
    contributes (dof/2)·log‖r‖², its value at the maximum-likelihood σ² = ‖r‖²/dof.
    The Gauss–Newton weights at θ are then 1/σ² (the current estimate for the
    estimated channels): iteratively reweighted least squares inside the LM loop.
    """

    def __init__(self, evaluator, meta, n_theta):
        self.ev = evaluator
        self.meta = meta
        self.n_theta = n_theta
        # The windows of one log share its noise levels (pooled over the windows).
        self.groups = [m.get("group", i) for i, m in enumerate(meta)]
        self.group_dof = {}
        for g, m in zip(self.groups, meta, strict=True):
            self.group_dof[g] = self.group_dof.get(g, 0.0) + m["dof"]

    def sigmas(self, state):
        pooled = {}
        for g, r in zip(self.groups, state["r"], strict=True):
            pooled[g] = pooled.get(g, 0.0) + np.sum(r**2, axis=1)
        out = []
        for g, m in zip(self.groups, self.meta, strict=True):
            est = np.sqrt(pooled[g] / self.group_dof[g])
            floor = 1e-12 * np.maximum(m["spread"], 1e-300)
            out.append(np.where(m["estimated"], np.maximum(est, floor), m["sigma"]))
        return out

    def value(self, state):
        if not state["ok"]:
            return math.inf
        total = 0.0
        for m, r, sig in zip(self.meta, state["r"], self.sigmas(state), strict=True):
            ss = np.sum(r**2, axis=1)
            est = m["estimated"]
            total += float(np.sum(ss[~est] / (2 * m["sigma"][~est] ** 2)))
            total += float(np.sum(m["dof"][est] * np.log(sig[est])))
        return total

    def gauss_newton(self, state):
        """(gradient, information, weighted residual sum of squares) at the state.

        The information is a dense matrix, or (more than ``_DENSE_LIMIT`` unknowns:
        the windows of long logs) an :class:`_Arrow`, its block-arrow form."""
        g = np.zeros(self.n_theta)
        wss = 0.0
        n_fit = self.ev.n_fit
        dense = self.n_theta <= _DENSE_LIMIT
        if dense:
            H = np.zeros((self.n_theta, self.n_theta))
        else:
            A = np.zeros((n_fit, n_fit))
            blocks = []
        for i, sig in enumerate(self.sigmas(state)):
            w = 1.0 / sig**2
            idx = self.ev.indices(i)
            g[idx] += np.einsum("c,cp->p", w, state["grad"][i])
            Hi = np.einsum("c,cpq->pq", w, state["info"][i])
            if dense:
                H[np.ix_(idx, idx)] += Hi
            else:
                a, b = self.ev.blocks[i]
                A += Hi[:n_fit, :n_fit]
                blocks.append((a, b, Hi[:n_fit, n_fit:], Hi[n_fit:, n_fit:]))
            wss += float(np.sum(w * np.sum(state["r"][i] ** 2, axis=1)))
        if not dense:
            H = _Arrow(n_fit, self.n_theta, A, blocks)
        return g, H, wss


#: Above this many unknowns the information matrix is kept in block-arrow form.
_DENSE_LIMIT = 1500


class _Arrow:
    """A symmetric block-arrow matrix: the physical block A (n_fit, n_fit), and per
    experiment (window) its nuisance block C_i and coupling B_i (n_fit, m_i); the
    nuisance blocks of different experiments do not couple. Solves by the Schur
    complement on the physical block, O(Σ m_i³) instead of O((Σ m_i)³)."""

    def __init__(self, n_fit, n, A, blocks):
        self.n_fit, self.n, self.A, self.blocks = n_fit, n, A, blocks

    def diag(self):
        d = np.zeros(self.n)
        d[: self.n_fit] = np.diag(self.A)
        for a, b, _, C in self.blocks:
            d[a:b] = np.diag(C)
        return d

    def __matmul__(self, x):
        x = np.asarray(x)
        n = self.n_fit
        out = np.zeros(self.n)
        out[:n] = self.A @ x[:n]
        for a, b, B, C in self.blocks:
            out[:n] += B @ x[a:b]
            out[a:b] = B.T @ x[:n] + C @ x[a:b]
        return out

    def _inv(self, C, exact):
        return np.linalg.inv(C) if exact else np.linalg.pinv(C)

    def marginal(self, add=None, exact=False):
        """A − Σ B_i C_i⁻¹ B_iᵀ (pseudo-inverse unless ``exact``), with an optional
        diagonal ``add`` (length n) on the whole matrix first."""
        n = self.n_fit
        S = self.A.copy()
        if add is not None:
            S[np.diag_indices(n)] += add[:n]
        for a, b, B, C in self.blocks:
            if add is not None:
                C = C + np.diag(add[a:b])
            S -= B @ self._inv(C, exact) @ B.T
        return S

    def solve(self, g, add=None, exact=True):
        """x with (H + diag(add)) x = g; least squares on singular blocks unless
        ``exact``."""
        n = self.n_fit
        S = self.A.copy()
        rhs = g[:n].copy()
        if add is not None:
            S[np.diag_indices(n)] += add[:n]
        parts = []
        for a, b, B, C in self.blocks:
            if add is not None:
                C = C + np.diag(add[a:b])
            Ci = self._inv(C, exact)
            X = Ci @ np.column_stack([B.T, g[a:b]])
            S -= B @ X[:, :n]
            rhs -= B @ X[:, n]
            parts.append((a, b, X))
        if exact:
            x_phys = np.linalg.solve(S, rhs)
        else:
            x_phys = np.linalg.lstsq(S, rhs, rcond=None)[0]
        x = np.zeros(self.n)
        x[:n] = x_phys
        for a, b, X in parts:
            x[a:b] = X[:, n] - X[:, :n] @ x_phys
        return x


def _diag_of(H):
    return H.diag() if isinstance(H, _Arrow) else np.diag(H)


def _lstsq(H, g):
    if isinstance(H, _Arrow):
        return H.solve(g, exact=False)
    return np.linalg.lstsq(H, g, rcond=None)[0]


def _solve_damped(H, add, g):
    if isinstance(H, _Arrow):
        return H.solve(g, add=add, exact=True)
    return np.linalg.solve(H + np.diag(add), g)


def _levenberg_marquardt(
    obj: _Objective, theta, lower, upper, n_dof, *, max_iterations, step_tol=1e-3
):
    """Minimise the objective with box bounds by projection (Nielsen's damping update).

    Converged when the Gauss–Newton step is shorter than ``step_tol`` standard errors
    (its length in the metric of the information matrix, scaled by the residual
    variance), or when no step decreases the objective while the Gauss–Newton step is
    below 1% of a standard error (the ODE solver's precision). Returns
    (θ, state, iterations, converged, message).
    """
    state = obj.ev(theta)
    if not state["ok"]:
        return theta, state, 0, False, "the model cannot be run at the starting point"
    value = obj.value(state)
    mu, nu = 1e-3, 2.0
    it = 0
    while True:
        g, H, wss = obj.gauss_newton(state)
        s2 = max(wss / max(n_dof, 1), 1e-300)
        step_gn = -_lstsq(H, g)
        length2 = float(step_gn @ (H @ step_gn)) / s2
        if length2 < step_tol**2:
            return theta, state, it, True, "Gauss-Newton step below tolerance"
        if it >= max_iterations:
            return theta, state, it, False, "iteration limit reached"
        dH = _diag_of(H)
        d = np.maximum(dH, 1e-12 * max(np.max(dH), 1e-300))
        step = -_solve_damped(H, mu * d, g)
        trial = np.clip(theta + step, lower, upper)
        step = trial - theta
        it += 1
        new = obj.ev(trial)
        value_new = obj.value(new)
        predicted = -(g @ step + 0.5 * step @ (H @ step))
        rho = (value - value_new) / predicted if predicted > 0 else -1.0
        if math.isfinite(value_new) and rho > 1e-4:
            theta, state, value = trial, new, value_new
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
        else:
            if length2 < 1e-4:
                return (
                    theta,
                    state,
                    it,
                    True,
                    "no further decrease at the solver's precision",
                )
            mu *= nu
            nu *= 2.0
            if mu > 1e12:
                # No step decreases the cost: the remaining Gauss–Newton step is
                # below what the solver's precision resolves in the objective (a
                # long log sums the solver's error over many samples). Converged
                # if the fitted parameters' own step (in their marginal metric,
                # the nuisance coordinates integrated out) is below 10% of a
                # standard error; the message gives its size.
                n_fit = obj.ev.n_fit
                phys = step_gn[:n_fit]
                S = _marginal_information(H, n_fit)
                phys_len = math.sqrt(max(float(phys @ S @ phys) / s2, 0.0))
                if phys_len < 0.1:
                    return (
                        theta,
                        state,
                        it,
                        True,
                        "no further decrease at the solver's precision (remaining "
                        f"step {100 * phys_len:.2g}% of a standard error)",
                    )
                return theta, state, it, False, "no step decreases the cost: stuck"


# --------------------------------------------------------------------------------------
# identify
# --------------------------------------------------------------------------------------


def identify(
    logs,
    scenarios,
    *,
    fit: Sequence[str],
    fixed: Mapping[str, float] | None = None,
    bounds: Mapping[str, tuple] | None = None,
    noise=None,
    initial: Mapping[str, float] | None = None,
    input: str = "capstan",
    smoothing: float | None = None,
    input_correction: float | None = 0.5,
    window: float | None = 20.0,
    starts: int = 1,
    start_spread: float = 3.0,
    seed: int = 0,
    max_iterations: int = 60,
    options: SolverOptions | None = None,
    warn: bool = True,
) -> IdentificationResult:
    """Fit physical parameters of the funicular to measured logs.

    **Model and input.** Each log is one experiment. Its input (``input="capstan"``:
    the logged capstan speed, else angle, as prescribed capstan kinematics;
    ``"torque"``: the logged motor torque driving the full three-body model) is rebuilt
    by a cubic smoothing spline (λ by generalised cross-validation unless
    ``smoothing`` is given; see :func:`difffun.smoothing_spline`), integrated exactly
    where a position is needed, so the noise is never differentiated. A smoothed input
    still errs at low frequencies (the integral of the speed noise wanders like a
    random walk, millimetres over a run, which the car positions see), so by default
    an *input correction* on coarse cubic B-splines (knot spacing
    ``input_correction`` s) is fitted per experiment together with the parameters,
    and the input channel becomes an output too (errors in variables). Its
    uncertainty then enters the covariance of the physical parameters.
    ``input_correction=None`` takes the smoothed input as exact and does not fit the
    input channel.

    The initial speed is the (corrected) input's at t = 0 (torque mode: the first
    logged speed, else position, column, smoothed). Every other logged column is an
    output; position columns are compared up to a constant offset (their origin in a
    log is arbitrary), profiled out exactly.

    **Fit.** The weighted residuals (fitted − measured)/σ of all experiments are
    minimised jointly by Levenberg–Marquardt with the exact Jacobian through the ODE
    solver (forward mode, ``diffrax.ForwardMode``: one tangent per coordinate). A
    parameter that is positive is fitted as log(p/p₀) (p₀ the starting guess), any
    other as (p − p₀)/|p₀| (or over its bound range when p₀ = 0): the coordinates are
    dimensionless and of order one. Bounds are enforced by projection. The covariance
    is the Gauss–Newton (JᵀJ)⁻¹, scaled by the residual variance when any noise level
    was estimated; standard errors and 95% intervals are linearised (Bates & Watts
    1988, ch. 2). Where the information matrix is singular (a zero diagonal, or a
    condition number of its unit-diagonal marginal above ``SINGULAR_LIMIT``), the
    parameters involved get an infinite standard error, an unbounded interval and
    NaN correlations, the result says so (``singular``, ``unidentifiable``,
    ``nan_correlations``, ``warnings``) and an :class:`IdentifiabilityWarning` is
    raised: no pseudo-inverse value is passed off as a standard error.

    **Long logs.** A whole-log fit costs memory and time in proportion to
    samples × (duration / ``input_correction``) (the Jacobian of every sample in
    every correction coefficient), which is gigabytes and minutes at 30,000 samples.
    A log at least three ``window`` lengths long is therefore cut into windows of
    equal sample count; each window is one experiment of the joint fit, with every
    sample counted exactly once (consecutive windows share their boundary sample,
    counted by the earlier one), its own input correction (the same knot spacing),
    and its own fitted start state (4 coordinates, 6 in torque mode; the first
    window starts from steady motion like a whole log). The windows of a log share
    its noise levels, estimated from all of them, and the position offsets are
    profiled per window. Nothing is decimated or down-weighted: the Fisher
    information is the sum of the windows' information with their nuisance
    coordinates (corrections, start states) integrated out exactly (Schur
    complement of the block-arrow information matrix), so the standard errors are
    those of the windowed model. What the windows give up is the continuity of the
    state between windows and the positions' common origin, so the intervals are
    slightly wider than those of a whole-log fit, never narrower. Memory is
    bounded by one window (plus the log itself); time grows linearly with the
    duration.

    Args:
        logs: one log or a sequence: :class:`~difffun.Log` objects or CSV paths.
        scenarios: the known values per experiment: one :class:`~difffun.Scenario`,
            :class:`~difffun.FunicularParams` or TOML path for all logs, or one per
            log. The first one's values of the fitted parameters are the starting
            guess; each one's solver tolerances are used. Their law, run duration
            and initial speed are not: the log gives the input, the duration and
            the initial speed (torque mode falls back on the scenario's speed when
            the log has no speed or position column).
        fit: names of the fitted :class:`~difffun.FunicularParams` fields (shared by
            every experiment).
        fixed: name -> value set in every experiment (overrides the scenarios).
        bounds: name -> (low, high) for fitted parameters; ``None`` for an open side.
        noise: channel -> standard deviation (SI units) for all experiments, or a list
            of such dicts, one per experiment. The σ of every channel not given is
            estimated with the parameters (maximum likelihood, profiled out): at
            each iterate it is the RMS of the channel's residuals, so the
            Gauss–Newton weights are re-estimated as the fit proceeds.
        initial: name -> starting value (overrides the scenarios).
        input: ``"capstan"`` or ``"torque"``.
        smoothing: λ (s³) of the input's smoothing spline; ``None`` chooses it by GCV.
        input_correction: knot spacing (s) of the fitted input correction, or
            ``None`` for none. The default 0.5 s (43 coefficients per 20 s log) gave,
            on the test bed of experiments/identify_wire.py, the same estimates and
            interval coverage as the exact input; 1 s and 2 s left biases of about
            0.5 and 1 standard error.
        window: length (s) of the windows a long log is cut into, or ``None`` to fit
            every log whole. A log at least three windows long is fitted as
            ⌊duration/window⌋ windows of equal sample count (see **Long logs**);
            shorter logs are fitted whole, exactly as without windows.
        starts: number of starts. The first is the guess; the others are drawn
            log-uniformly within a factor ``start_spread`` of it (within the bounds
            where given). The best converged start wins.
        seed: seed of the extra starts.
        max_iterations: Levenberg–Marquardt iterations per start.
        options: solver options (default: each scenario's); the adjoint is always
            ``diffrax.ForwardMode()``.
        warn: also raise :class:`IdentifiabilityWarning` (besides listing it in the
            result) when the information matrix is ill-conditioned.

    Returns:
        An :class:`IdentificationResult`.

    Raises:
        DifffunInputError: bad logs or scenarios (with the file and row), unknown
            names, a log without the chosen input or without outputs, bad bounds or
            noise levels, a scenario that cannot run at the starting guess.
    """
    t_start = time.perf_counter()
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
    names = []
    for log in logs:
        name, k = log.name, 2
        while name in names:
            name, k = f"{log.name}_{k}", k + 1
        names.append(name)
    noise_tables = _noise_table(noise, len(logs), names)

    # Parameters per experiment, the starting guess and the coordinates.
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
    n_fit = len(fit)

    # Experiments: rebuild the input, pick the outputs, check the scenario at the guess.
    data, structs, meta, at_zero = [], [], [], {}
    for k, (log, p, (_, v0_scen, opts), ename) in enumerate(
        zip(logs, params_list, scen, names, strict=True)
    ):
        opts = options or opts
        opts = dataclasses.replace(opts, adjoint=diffrax.ForwardMode())
        p_guess = p.replace(**guess)
        radius = float(p_guess.capstan_radius)
        n_win = 1 if window is None else max(1, int(log.duration // window))
        if n_win < 3:
            n_win = 1  # up to 3 windows long: fitted whole, as one experiment
        # Windows carry their own correction; the whole log's input has none (its
        # basis would be (samples × duration/spacing), gigabytes for an hour).
        whole_corr = input_correction if n_win == 1 else None
        if input == "capstan":
            src = next(
                (c for c in ("capstan_speed", "capstan_angle") if c in log), None
            )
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
            law, sfit = build(log.t, log[src], radius, smoothing, whole_corr)
            drive = CapstanKinematics(law)
            # Θ̇(0) of the smoothed input (the correction starts at zero); in the fit the
            # initial speed follows the corrected law (see _model_of).
            v0 = float(sfit(0.0)) if src == "capstan_speed" else float(sfit(0.0, 1))
            v0_is_rate = True
        else:
            if "motor_torque" not in log:
                raise DifffunInputError(
                    f"log {log.name!r} has no motor_torque column: the torque input "
                    "cannot be rebuilt; log it, or use the capstan motion as the input "
                    "(input='capstan', --input capstan)"
                )
            src = "motor_torque"
            torque, sfit = SmoothedTorque.from_samples(
                log.t, log[src], smoothing, whole_corr
            )
            drive = MotorTorque(torque)
            v0, v0_is_rate = _initial_speed(log, radius, v0_scen, smoothing)
        inputs = () if input_correction is not None else _INPUT_CHANNELS[input]
        channels = tuple(c for c in log.names if c not in inputs)
        if not channels or channels == (src,):
            raise DifffunInputError(
                f"log {log.name!r} has no output to fit: besides the input ({src}) it "
                "must log at least one of "
                + ", ".join(c for c in CHANNELS if c not in _INPUT_CHANNELS[input])
            )
        sigma = np.array([noise_tables[k].get(c, math.nan) for c in channels])
        estimated = ~np.isfinite(sigma)
        sigma = np.where(estimated, 1.0, sigma)
        # Correction coordinates in units of the input's noise level.
        if src in noise_tables[k]:
            corr_unit = noise_tables[k][src]
        else:
            spread = float(np.std(log[src])) or 1.0
            corr_unit = max(noise_estimate(log.t, log[src]), 1e-6 * spread)
        if src == "capstan_angle":
            corr_unit = corr_unit / max(float(np.mean(np.diff(log.t))), 1e-12)
        holder = law if input == "capstan" else torque
        base, basis = holder.samples(log.t)
        rim = radius * base[0] if input == "capstan" else np.zeros(1)
        _check_start(
            p_guess,
            v0 * radius if v0_is_rate else v0,
            drive,
            log.duration,
            (float(rim.min()), float(rim.max())),
            ename,
        )
        offsets = tuple(c in _OFFSET_CHANNELS for c in channels)
        struct = _Structure(
            fit=fit,
            logscale=tuple(logscale),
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
            "correction_knot_spacing_s": input_correction,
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
        check = (p_guess, v0 * radius if v0_is_rate else v0, drive, log.duration)
        if n_win == 1:
            data.append(
                _Data(
                    params=p_guess,
                    drive=drive,
                    v0=jnp.asarray(v0, dtype=float),
                    corr_scale=jnp.asarray(corr_unit, dtype=float),
                    ts=jnp.asarray(log.t),
                    input_base=jnp.asarray(base),
                    input_corr=jnp.asarray(basis),
                    measured=jnp.asarray(np.stack([log[c] for c in channels])),
                    ref=jnp.asarray(ref, dtype=float),
                    scale=jnp.asarray(scale, dtype=float),
                )
            )
            structs.append(struct)
            n = log.t.shape[0]
            meta.append(
                {
                    **common,
                    "dof": np.array(
                        [n - (1 if o else 0) for o in offsets], dtype=float
                    ),
                    "n": n,
                    "n_corr": holder.n_correction,
                    "n_input_corr": holder.n_correction,
                    "window": None,
                    "check": check,
                    "smoothing": smoothing_meta,
                }
            )
        else:
            _add_windows(
                at_zero,
                data,
                structs,
                meta,
                log,
                holder,
                input,
                n_win,
                input_correction,
                struct,
                common,
                check,
                smoothing_meta,
                {
                    "params": p_guess,
                    "v0": v0,
                    "corr_unit": corr_unit,
                    "radius": radius,
                    "channels": channels,
                    "ref": ref,
                    "scale": scale,
                    "n_fit": n_fit,
                },
            )

    blocks, at = [], n_fit
    for m in meta:
        blocks.append((at, at + m["n_corr"]))
        at += m["n_corr"]
    n_theta = at
    lower = np.array(lower + [-math.inf] * (n_theta - n_fit))
    upper = np.array(upper + [math.inf] * (n_theta - n_fit))
    n_res = sum(m["n"] * len(m["channels"]) for m in meta)
    n_dof = n_res - n_theta - sum(sum(m["offsets"]) for m in meta)
    if n_dof < 1:
        raise DifffunInputError(
            f"too few samples: {n_res} residuals for {n_theta} unknowns; log longer or "
            "more channels, or use a coarser input correction"
        )
    any_estimated = any(bool(np.any(m["estimated"])) for m in meta)
    objective = _Objective(_Evaluator(data, structs, n_fit, blocks), meta, n_theta)
    objective.ev.at_zero = at_zero

    # The model must run at the guess (a solver failure is reported clearly).
    first = objective.ev(np.zeros(n_theta))
    if not first["ok"]:
        _explain_failed_start(meta)

    # Starts: the guess, then random physical starts (corrections start at zero).
    rng = np.random.default_rng(seed)
    theta0s = [np.zeros(n_theta)]
    for _ in range(starts - 1):
        th = np.zeros(n_theta)
        for j in range(n_fit):
            span = math.log(start_spread) if logscale[j] else (start_spread - 1.0)
            th[j] = rng.uniform(max(lower[j], -span), min(upper[j], span))
        theta0s.append(th)

    iterations = 0
    start_log = []
    best = None
    for th0 in theta0s:
        th, state, its, conv, msg = _levenberg_marquardt(
            objective, th0, lower, upper, n_dof, max_iterations=max_iterations
        )
        iterations += its
        value = objective.value(state)
        start_log.append(
            {
                "start": _phys(th0[:n_fit], ref, scale, logscale, fit),
                "estimate": _phys(th[:n_fit], ref, scale, logscale, fit),
                "objective": value,
                "converged": bool(conv),
            }
        )
        key = (not conv, value)
        if best is None or key < best[0]:
            best = (key, th, state, conv, msg)
    _, theta, state, converged, message = best

    ok = state["ok"]
    if not ok:
        converged = False
        message = "the model cannot be run at the final estimate"
    values = np.array(_values_np(theta[:n_fit], ref, scale, logscale))
    sigmas = objective.sigmas(state)
    _, H, wss = objective.gauss_newton(state)
    s2 = wss / n_dof if any_estimated else 1.0
    cov_theta, se_theta, corr, singular = _covariance(H, n_fit, s2, fit)
    dvalue = np.array(
        [v if lg else sc for v, lg, sc in zip(values, logscale, scale, strict=True)]
    )
    with np.errstate(invalid="ignore"):  # inf · 0 where a variance is infinite
        cov = cov_theta * np.outer(dvalue, dvalue)
    se = se_theta * np.abs(dvalue)
    ci = {}
    for j, k in enumerate(fit):
        if not math.isfinite(se_theta[j]):
            ci[k] = (0.0, math.inf) if logscale[j] else (-math.inf, math.inf)
        elif logscale[j]:
            ci[k] = (
                float(values[j] * math.exp(-_Z95 * se_theta[j])),
                float(values[j] * math.exp(_Z95 * se_theta[j])),
            )
        else:
            ci[k] = (float(values[j] - _Z95 * se[j]), float(values[j] + _Z95 * se[j]))

    cond, notes = _identifiability(H, n_fit, fit, corr, se_theta)
    notes.extend(singular["notes"])
    if warn:
        for note in notes:
            warnings.warn(note, IdentifiabilityWarning, stacklevel=2)
    if not converged:
        notes.append(f"the fit did not converge: {message}")

    estimates = {k: float(v) for k, v in zip(fit, values, strict=True)}
    rms, noise_used, fits, final_params, smoothing_info = {}, {}, [], [], {}
    for k_log, log in enumerate(logs):
        idxs = [i for i, m in enumerate(meta) if m["group"] == k_log]
        m0 = meta[idxs[0]]
        count = sum(meta[i]["n"] for i in idxs)
        ss = sum(np.sum(state["r"][i] ** 2, axis=1) for i in idxs)
        rms[m0["name"]] = {
            c: float(np.sqrt(ss[j] / count)) for j, c in enumerate(m0["channels"])
        }
        noise_used[m0["name"]] = {
            c: float(sigmas[idxs[0]][j]) for j, c in enumerate(m0["channels"])
        }
        fitted = {"t": log.t}
        for j, c in enumerate(m0["channels"]):
            meas = log[c]
            pred = np.empty(meas.shape)
            for i in idxs:
                a, b, first = meta[i]["window"] or (0, meas.shape[0] - 1, 0)
                part = state["pred"][i][j][first - a :]
                if m0["offsets"][j]:
                    part = part + np.mean(meas[first : b + 1] - part)
                pred[first : b + 1] = part
            fitted[c] = (meas, pred)
        fits.append(fitted)
        final_params.append(data[idxs[0]].params.replace(**estimates))
        info = dict(m0["smoothing"])
        corr_ss = 0.0
        for i in idxs:
            a, _ = blocks[i]
            kc = meta[i]["n_input_corr"]
            if kc:
                basis = np.asarray(data[i].input_corr)[1 if input == "capstan" else 0]
                w = meta[i]["window"]
                basis = basis[w[2] - w[0] :] if w else basis
                corr_ss += float(
                    np.sum((basis @ (theta[a : a + kc] * meta[i]["corr_unit"])) ** 2)
                )
        info["correction_rms"] = float(np.sqrt(corr_ss / count))
        smoothing_info[m0["name"]] = info
    return IdentificationResult(
        names=fit,
        estimates=estimates,
        std_errors={k: float(v) for k, v in zip(fit, se, strict=True)},
        ci95=ci,
        correlation=corr,
        covariance=cov,
        rms_residuals=rms,
        noise=noise_used,
        noise_estimated=any_estimated,
        converged=bool(converged),
        iterations=int(iterations),
        wall_time_s=time.perf_counter() - t_start,
        objective=float(objective.value(state)),
        condition_number=cond,
        warnings=tuple(notes),
        message=message,
        initial=guess,
        experiments=tuple(names),
        params=tuple(final_params),
        fits=tuple(fits),
        input_smoothing=smoothing_info,
        starts=tuple(start_log),
        singular=singular["singular"],
        unidentifiable=singular["unidentifiable"],
        nan_correlations=singular["nan_correlations"],
    )


#: Scale of the fitted start state of a window (m, m/s; rad, rad/s in torque mode).
_START_SCALE = 1e-3


def _window_bounds(n: int, n_win: int):
    """(first, last, first counted) sample of each window: windows of equal sample
    count N + 1 that share their end samples (each is counted once, by the earlier
    window); the last one ends at the last sample and counts what is left."""
    size = -(-(n - 1) // n_win)  # N, rounded up
    out = []
    for j in range(n_win):
        a = min(j * size, n - 1 - size)
        b = a + size
        first = 0 if j == 0 else out[-1][1] + 1
        out.append((a, b, first))
        if b >= n - 1:
            break
    return out


def _add_windows(
    at_zero,
    data,
    structs,
    meta,
    log,
    holder,
    mode,
    n_win,
    spacing,
    struct,
    common,
    check,
    smoothing_meta,
    known,
):
    """The experiments of a long log cut into windows (see identify's ``window``).

    Each window is the log's smoothed input on its samples (the same piecewise
    polynomial, times shifted to start at 0), with its own input correction, and
    starts from a *fitted* state (reference: the state that the previous window
    reaches at the starting guess), except the first, which starts from the log's
    steady motion as a whole-log fit does. Each sample counts once; the windows of
    a log share its noise levels."""
    t = log.t
    bounds = _window_bounds(t.shape[0], n_win)
    coefs = np.asarray(holder.coefs)
    n_state = 4 if mode == "capstan" else 6
    n_fit = known["n_fit"]
    measured_all = np.stack([log[c] for c in known["channels"]])
    shared = None  # (times, basis on device): the same for evenly spaced windows
    v0 = jnp.asarray(known["v0"], dtype=float)
    prev = None  # (first sample, saved states) of the previous window at the guess
    for j, (a, b, first) in enumerate(bounds):
        tw = t[a : b + 1] - t[a]
        if mode == "capstan":
            law = SmoothingSplineLaw(tw, coefs[a:b], known["radius"], spacing)
            drive, holder_w = CapstanKinematics(law), law
        else:
            holder_w = SmoothedTorque(tw, coefs[a:b], spacing)
            drive = MotorTorque(holder_w)
        base, basis = holder_w.samples(tw)
        if (
            shared is not None
            and shared[0].shape == tw.shape
            and np.allclose(shared[0], tw, rtol=0.0, atol=1e-9 * (tw[-1] / tw.size))
            and shared[1].shape == basis.shape
        ):
            basis_dev = shared[1]
        else:
            basis_dev = jnp.asarray(basis)
            shared = (tw, basis_dev)
        weight = np.ones(tw.shape)
        weight[: first - a] = 0.0
        free = j > 0
        y0_ref = np.zeros(n_state)
        if free:
            y0_ref = prev[1][a - prev[0]]
        d = _Data(
            params=known["params"],
            drive=drive,
            v0=v0,
            corr_scale=jnp.asarray(known["corr_unit"], dtype=float),
            ts=jnp.asarray(tw),
            input_base=jnp.asarray(base),
            input_corr=basis_dev,
            measured=jnp.asarray(measured_all[:, a : b + 1]),
            ref=jnp.asarray(known["ref"], dtype=float),
            scale=jnp.asarray(known["scale"], dtype=float),
            weight=jnp.asarray(weight),
            y0_ref=jnp.asarray(y0_ref, dtype=float),
            y0_scale=jnp.full(n_state, _START_SCALE),
            v0_statics=v0,
        )
        st = dataclasses.replace(struct, free_start=free, masked=True)
        k_corr = holder_w.n_correction
        n_nuis = k_corr + (n_state if free else 0)
        outputs = _residuals_and_jacobian(jnp.zeros(n_fit + n_nuis), d, st)
        at_zero[len(data)] = outputs
        ok = outputs[3]
        prev = (a, np.asarray(outputs[5]))
        data.append(d)
        structs.append(st)
        cnt = b - first + 1
        meta.append(
            {
                **common,
                "dof": np.array(
                    [cnt - (1 if o else 0) for o in common["offsets"]], dtype=float
                ),
                "n": cnt,
                "n_corr": n_nuis,
                "n_input_corr": k_corr,
                "window": (a, b, first),
                "check": check if j == 0 else None,
                "smoothing": {
                    **smoothing_meta,
                    "windows": len(bounds),
                    "correction_terms": k_corr * len(bounds),
                },
            }
        )
        if not bool(ok):
            break  # the evaluation at the guess fails and explains why


def _explain_failed_start(meta) -> None:
    """Raise a clear error for an experiment that cannot run at the guess."""
    from .._engine.simulate import simulate
    from .._engine.solve import failure_message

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
    from .._engine.simulate import check_scenario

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


def _values_np(theta, ref, scale, logscale):
    return [
        r * math.exp(t) if lg else r + s * t
        for t, r, s, lg in zip(theta, ref, scale, logscale, strict=True)
    ]


def _phys(theta, ref, scale, logscale, fit):
    return dict(
        zip(
            fit,
            (float(v) for v in _values_np(theta, ref, scale, logscale)),
            strict=True,
        )
    )


def _marginal_information(H_full, n_fit):
    """Information on the physical coordinates with the nuisance ones (input
    corrections) integrated out: the Schur complement A − B C⁺ Bᵀ."""
    if isinstance(H_full, _Arrow):
        return H_full.marginal()
    H_full = np.asarray(H_full)
    if H_full.shape[0] == n_fit:
        return H_full
    A = H_full[:n_fit, :n_fit]
    B = H_full[:n_fit, n_fit:]
    C = H_full[n_fit:, n_fit:]
    return A - B @ np.linalg.pinv(C) @ B.T


def _covariance(H_full, n_fit, s2, fit):
    """Marginal covariance of the physical coordinates, their standard errors and
    correlations, and what is singular about them.

    Where the marginal information S is regular, cov = s2·S⁻¹ (equal to the physical
    block of (JᵀJ)⁻¹). Where it is singular (a zero diagonal, or a condition number of
    the unit-diagonal S above SINGULAR_LIMIT), the parameters with a component in a
    null direction get an infinite variance and NaN covariances; the others (if
    any) keep the covariance of the regular part, which is the right one for them
    (they are orthogonal to the null space). Every NaN correlation is listed.
    """
    S = _marginal_information(H_full, n_fit)
    S = 0.5 * (S + S.T)
    d = np.diag(S).copy()
    live = np.isfinite(d) & (d > 1e-300)
    bad = set(np.flatnonzero(~live).tolist())
    cov = np.full((n_fit, n_fit), np.nan)
    idx = np.flatnonzero(live)
    if idx.size:
        dn = 1.0 / np.sqrt(d[idx])
        Ss = S[np.ix_(idx, idx)] * np.outer(dn, dn)
        if np.all(np.isfinite(Ss)):
            eig, vec = np.linalg.eigh(Ss)
            null = eig <= eig[-1] / SINGULAR_LIMIT
            keep = ~null
            inv = (vec[:, keep] / eig[keep]) @ vec[:, keep].T
            if np.any(null):
                involved = np.linalg.norm(vec[:, null], axis=1) > 1e-6
                bad |= set(idx[involved].tolist())
            cov[np.ix_(idx, idx)] = s2 * inv * np.outer(dn, dn)
        else:
            bad |= set(idx.tolist())
    bad = sorted(bad)
    for j in bad:
        cov[j, :] = np.nan
        cov[:, j] = np.nan
        cov[j, j] = math.inf
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    se = np.where(np.isnan(np.diag(cov)), math.inf, se)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    corr = np.where(np.isfinite(corr), corr, np.nan)
    for j in range(n_fit):
        if j not in bad and np.isfinite(se[j]) and se[j] > 0:
            corr[j, j] = 1.0
    nan_pairs = tuple(
        (fit[i], fit[j])
        for i in range(n_fit)
        for j in range(i + 1, n_fit)
        if np.isnan(corr[i, j])
    )
    notes = []
    names = tuple(fit[j] for j in bad)
    if names:
        notes.append(
            "the information matrix is singular: "
            + ", ".join(names)
            + (" is" if len(names) == 1 else " are")
            + " not identifiable from these logs (standard error inf, interval "
            "unbounded, correlations NaN); fix "
            + ("it" if len(names) == 1 else "some of them")
            + ", or log an experiment that determines "
            + ("it" if len(names) == 1 else "them")
        )
    if nan_pairs:
        notes.append(
            "undefined (NaN) correlations: "
            + ", ".join(f"{a}/{b}" for a, b in nan_pairs)
        )
    return (
        cov,
        se,
        corr,
        {
            "singular": bool(names),
            "unidentifiable": names,
            "nan_correlations": nan_pairs,
            "notes": notes,
        },
    )


def _identifiability(H_full, n_fit, fit, corr, se_theta):
    """Condition number of the unit-diagonal (marginal) information matrix of the
    physical parameters, and warnings."""
    notes = []
    # Marginal information: the Schur complement of the correction block.
    H = _marginal_information(H_full, n_fit)
    d = np.diag(H)
    dead = [k for k, v in zip(fit, d, strict=True) if not v > 1e-300]
    if dead:
        notes.append(
            "the logs carry no information on "
            + ", ".join(dead)
            + ": the outputs do not depend on it; fix it or log other channels"
        )
        return math.inf, notes
    dn = 1.0 / np.sqrt(d)
    Hs = H * np.outer(dn, dn)
    eig, vec = np.linalg.eigh(Hs)
    cond = float(eig[-1] / eig[0]) if eig[0] > 0 else math.inf
    if cond > CONDITION_LIMIT:
        v = vec[:, 0]
        order = np.argsort(-np.abs(v))
        involved = [fit[i] for i in order if abs(v[i]) > 0.3]
        notes.append(
            f"the information matrix is ill-conditioned (condition number {cond:.3g} > "
            f"{CONDITION_LIMIT:g}): {' and '.join(involved)} are not separately "
            "identifiable from these logs; fix one of them, or log an experiment that "
            "separates them"
        )
    elif len(fit) > 1:
        off = np.abs(corr - np.eye(len(fit)))
        off = np.where(np.isfinite(off), off, 0.0)
        i, j = np.unravel_index(np.argmax(off), off.shape)
        if off[i, j] > 0.999:
            notes.append(
                f"{fit[i]} and {fit[j]} are almost fully correlated "
                f"({corr[i, j]:+.4f}): only a combination of them is well determined"
            )
    for k, s in zip(fit, se_theta, strict=True):
        if math.isfinite(s) and s > 0.5:
            notes.append(f"{k} is poorly determined (relative standard error {s:.2g})")
    return cond, notes


# --------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------


def plot_identification(result: IdentificationResult, index: int, path) -> None:
    """One PNG for experiment ``index``: measured vs fitted, one panel per channel,
    with the residual underneath each. Written atomically."""
    from ..plotting import _plt, save_figure

    plt = _plt()
    fitted = result.fits[index]
    name = result.experiments[index]
    chans = [c for c in fitted if c != "t"]
    t = np.asarray(fitted["t"])
    height = 1.9 * len(chans) + 1.0
    fig, axes = plt.subplots(
        len(chans), 1, figsize=(9, height), sharex=True, squeeze=False
    )
    # Fixed margins: tight_layout costs about a second per figure.
    fig.subplots_adjust(
        left=0.13, right=0.98, top=1 - 0.75 / height, bottom=0.5 / height, hspace=0.45
    )
    for ax, c in zip(axes[:, 0], chans, strict=True):
        meas, pred = fitted[c]
        ax.plot(t, meas, ".", ms=1.5, color="0.55", label="measured")
        ax.plot(t, pred, "-", lw=1.2, color="C3", label="fitted")
        rms = result.rms_residuals[name][c]
        ax.set_ylabel(f"{c}\n[{COLUMN_UNITS[c]}]", fontsize=8)
        ax.set_title(f"{c}: RMS residual {rms:.3g} {COLUMN_UNITS[c]}", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="best")
    axes[-1, 0].set_xlabel("t [s]")
    est = ", ".join(f"{k} = {v:.4g}" for k, v in result.estimates.items())
    fig.suptitle(f"{name}: measured vs fitted\n{est}", fontsize=9)
    save_figure(fig, path)
