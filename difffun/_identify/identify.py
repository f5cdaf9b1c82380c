"""Grey-box parameter identification from measured logs (MATLAB's ``nlgreyest``, with
the exact Jacobian through the ODE solver).

The model is the funicular of model.md, driven by the input rebuilt from each log
(:mod:`difffun._identify.logs`): by default the logged capstan motion as prescribed
capstan kinematics, or the logged motor torque on the full three-body system. Every
other logged column is an output. The weighted output residuals of all experiments are
minimised together by Levenberg–Marquardt, with the Jacobian from forward-mode
differentiation through diffrax (``diffrax.ForwardMode``: one tangent per fitted
parameter, exact for the discretised solve).

Reference for the statistics: Bates & Watts, *Nonlinear Regression Analysis and Its
Applications* (1988), ch. 2 (Gauss–Newton covariance, linearised confidence intervals).

The method, in full (what :func:`identify` does):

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
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence

import numpy as np

from .._engine.solve import SolverOptions
from .._plant.params import refuse_stick_slip
from .experiments import (
    INPUTS,
    _check_options,
    _check_parameters,
    _coordinates,
    _experiments,
    _explain_failed_start,
    _layout,
    _logs_and_scenarios,
    _noise_table,
)
from .fit import _Evaluator, _multistart, _Objective, _start_points
from .result import (
    IdentifiabilityWarning,
    IdentificationResult,
    _result,
)
from .statistics import CONDITION_LIMIT, SINGULAR_LIMIT, _estimates

#: Default length (s) of the windows a long log is cut into (``identify(window=)``).
WINDOW = 20.0

__all__ = [
    "identify",
    "IdentificationResult",
    "IdentifiabilityWarning",
    "INPUTS",
    "CONDITION_LIMIT",
    "SINGULAR_LIMIT",
    "WINDOW",
]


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
    window: float | None = WINDOW,
    starts: int = 1,
    start_spread: float = 3.0,
    seed: int = 0,
    max_iterations: int = 60,
    options: SolverOptions | None = None,
    warn: bool = True,
) -> IdentificationResult:
    """Fit physical parameters of the funicular to measured logs.

    Each log is one experiment: its input (the capstan motion, or the motor torque)
    is rebuilt by a smoothing spline and drives the model; every other logged column
    is an output. The weighted residuals of all experiments are minimised jointly by
    Levenberg–Marquardt with the exact Jacobian through the ODE solver, with an
    input correction fitted per experiment (errors in variables) and long logs cut
    into windows; the covariance is the Gauss–Newton one. The module docstring of
    ``difffun._identify.identify`` gives the method in full (model and input, fit
    and statistics, long logs).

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
    _check_options(input, input_correction, window)
    logs, scen, names = _logs_and_scenarios(logs, scenarios)
    for params, _, _ in scen:
        refuse_stick_slip(params, "identify")
    fit, fixed, initial, bounds = _check_parameters(fit, fixed, initial, bounds, starts)
    noise_tables = _noise_table(noise, len(logs), names)
    params_list, coords = _coordinates(fit, scen, fixed, initial, bounds)
    how = {
        "input": input,
        "smoothing": smoothing,
        "input_correction": input_correction,
        "window": window,
        "options": options,
    }
    setup = _experiments(logs, scen, params_list, names, noise_tables, coords, how)
    blocks, n_theta, lower, upper, n_dof = _layout(setup.meta, coords)
    any_estimated = any(bool(np.any(m["estimated"])) for m in setup.meta)
    evaluator = _Evaluator(setup.data, setup.structs, len(fit), blocks)
    evaluator.at_zero = setup.at_zero
    objective = _Objective(evaluator, setup.meta, n_theta)
    if not objective.ev(np.zeros(n_theta))["ok"]:  # the model must run at the guess
        _explain_failed_start(setup.meta)
    theta0s = _start_points(n_theta, coords, starts, start_spread, seed)
    theta, state, converged, message, iterations, start_log = _multistart(
        objective, theta0s, (lower, upper), n_dof, max_iterations, coords
    )
    stats = _estimates(objective, state, theta, coords, n_dof, any_estimated, warn)
    fitted = (theta, state, converged, message, iterations, start_log)
    problem = (logs, names, setup, blocks, objective, input, any_estimated)
    return _result(coords, problem, fitted, stats, t_start)
