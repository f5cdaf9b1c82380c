"""Forward simulation of the funicular with diffrax, for every drive."""

from __future__ import annotations

import warnings
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._errors import (
    RESULTS,
    SCENARIO_CHECKS,
    DifffunInputError,
    LawNotFollowedWarning,
    _is_concrete,
    as_results,
    check_result,
    checks_already_made,
)
from .._laws import AbstractMotionLaw
from .._plant import model
from .._plant.params import FunicularParams
from . import programs
from .drives import AbstractDrive, CapstanKinematics, Motion, MotorTorque, Planner
from .friction import integrate_phases, with_phase
from .slack import slack_intervals
from .solution import Solution
from .solve import SolverOptions, check_saved_samples, integrate, raise_if_failed

__all__ = ["simulate", "plan", "check_scenario", "scenario_checks", "as_drive"]


def as_drive(drive) -> AbstractDrive:
    """A drive from a law (prescribed capstan kinematics), a drive, or a torque callable."""
    if isinstance(drive, AbstractDrive):
        return drive
    if isinstance(drive, AbstractMotionLaw):
        return CapstanKinematics(drive)
    if callable(drive):
        return MotorTorque(drive)
    raise DifffunInputError(
        "drive must be a motion law (capstan kinematics), a drive such as "
        "difffun.Planner(law), or a torque function f(t, state, params) -> N m; "
        f"got {type(drive).__name__}"
    )


def scenario_checks(p: FunicularParams, v0, drive: AbstractDrive, duration, guard=None):
    """The value checks of a scenario, in order, each with the member that names it.

    Args:
        p: the parameters (already :meth:`~difffun.FunicularParams.validate`-d).
        v0: the initial speed, m/s (a scalar).
        drive: the drive.
        duration: the run's length, s.
        guard: ``guard(v0, bad, member) -> v0``, applied after each check before the
            next is computed (:func:`check_scenario` raises through it, so a later
            check never sees a scenario an earlier one rejected); ``None``: none.

    Returns:
        ``(checks, v0)``: ``checks`` a list of ``(bad, member)`` (``bad`` a boolean,
        ``member`` the :class:`~difffun.RESULTS` member), and ``v0`` as passed
        through ``guard``. The first failing check of a point is its reason.
    """
    checks = []

    def add(bad, member):
        nonlocal v0
        checks.append((bad, member))
        if guard is not None:
            v0 = guard(v0, bad, member)

    add(~jnp.isfinite(v0), RESULTS.initial_speed_nonfinite)
    st = model.initial_statics(p, v0)
    add(st.tension1 <= 0, RESULTS.slack_wire_1)
    add(st.tension2 <= 0, RESULTS.slack_wire_2)
    end = drive.end_time(v0)
    add(~jnp.isfinite(end) | (end < 0), RESULTS.law_end_time)
    lo, hi = drive.imposed_travel(v0, duration)
    add(p.wire_length_1 <= hi, RESULTS.wire_1_too_short)
    add(p.wire_length_2 <= -lo, RESULTS.wire_2_too_short)
    return checks, v0


def check_scenario(params: FunicularParams, initial_speed, drive, duration):
    """Validate a scenario; return (checked params, checked v0, statics).

    Checks every parameter (:meth:`FunicularParams.validate`), then
    :func:`scenario_checks`: a finite initial speed, that neither wire is slack at
    t = 0, a law that ends, and that both wires are longer than the travel of the
    imposed law. Eagerly the errors are :class:`~difffun.DifffunInputError` (with the
    failing :class:`~difffun.RESULTS` member as ``.result``); under jit they are
    equinox runtime errors with the same message.
    """
    p = params.validate(scalar=True)
    v0 = jnp.asarray(initial_speed, dtype=float)
    if v0.ndim != 0:
        raise DifffunInputError(
            f"initial_speed (m/s) must be a scalar, one value per scenario; got shape "
            f"{v0.shape}. For several speeds, map the run: jax.vmap(lambda v: "
            "df.simulate(params, v, law))(speeds)"
        )
    if _is_concrete((p, v0, drive)):
        # Eagerly: every check's flag from one compiled program (one compilation,
        # kept by the persistent cache, instead of one per operation), then raised in
        # order, so the first failing check names the scenario's problem.
        flags = np.asarray(_scenario_flags(p, v0, drive, float(duration)))
        for bad, name in zip(flags, SCENARIO_CHECKS, strict=True):
            check_result(v0, bad, getattr(RESULTS, name))
    else:
        _, v0 = scenario_checks(p, v0, drive, duration, guard=check_result)
    return p, v0, model.initial_statics(p, v0)


@eqx.filter_jit
def _scenario_flags(p, v0, drive, duration):
    checks, _ = scenario_checks(p, v0, drive, duration)
    members = tuple(getattr(RESULTS, name) for name in SCENARIO_CHECKS)
    assert all(m == n for (_, m), n in zip(checks, members, strict=True))
    return jnp.stack([jnp.asarray(bad) for bad, _ in checks])


def _n_samples(duration: float, dt_save: float) -> int:
    n = int(round(duration / dt_save)) + 1
    return max(n, 2)


@eqx.filter_jit
def _run(
    params: FunicularParams,
    v0,
    drive: AbstractDrive,
    duration: float,
    n_samples: int,
    options: SolverOptions,
    audit: bool,
    throw: bool,
) -> Solution:
    """One run of possibly traced inputs, compiled, with its checks at run time
    (:func:`_run_body`)."""
    return _run_body(params, v0, drive, duration, n_samples, options, audit, throw,
                     False)


def _run_checked(params, v0, drive, duration, n_samples, options, audit) -> Solution:
    """The run of inputs that ``simulate`` checked eagerly: traced under
    :func:`~difffun._errors.checks_already_made`, so it carries no host callback,
    which is what lets JAX's persistent cache and :mod:`~difffun._engine.programs`
    keep it between processes (a failure is ``result``)."""
    with checks_already_made():
        return _run_body(params, v0, drive, duration, n_samples, options, audit, False,
                         True)


def _check_breakpoints_ascending(drive, v0):
    """Eagerly: the drive's breakpoints (s) are in ascending order, as the run that
    saves the state at them assumes (a law's contract; under jit, diffrax checks its
    save grid at run time)."""
    b = np.asarray(drive.breakpoints(v0), dtype=float)
    if np.any(np.diff(b) < 0):
        raise DifffunInputError(
            f"the law's breakpoints(v0) must be times in ascending order (s); got "
            f"{np.array2string(b, precision=4)}: sort them in the law's "
            "breakpoints()")


def _run_body(params, v0, drive, duration, n_samples, options, audit, throw, checked):
    """One run: check (unless ``checked``), integrate, observe at the samples,
    assemble the Solution."""
    if checked:
        p, v0, st = params, v0, model.initial_statics(params, v0)
    else:
        p, v0, st = check_scenario(params, v0, drive, duration)
    # The sample times are a constant of the program (duration and n_samples are
    # static), sorted and inside [0, duration] by construction; the breakpoints are
    # clipped into it and ascending (every law's contract: checked eagerly by
    # simulate before a checked run, by diffrax's check of its save grid otherwise).
    # Not sorted here: with the ranks' scatter of `ascending` (XLA's CPU sort cannot be
    # serialised) the forward-mode gradient of a run was about 30% slower
    # (experiments/bench_simulate.py), most likely because XLA no longer sees the
    # breakpoints as constants; a one-hot variant without the scatter was no faster.
    ts = np.linspace(0.0, duration, n_samples)
    breaks = jnp.clip(drive.breakpoints(v0), 0.0, duration)
    n_base = drive.initial_state(p, st, v0).shape[0]
    run = _integrate_run(drive, p, st, v0, duration, ts, breaks, options, audit)
    result, num_steps, ys, ys_breaks, phases, break_phases, events = run
    if throw:
        ys = raise_if_failed(ys, result)
    motion, jerk, followed = _observe_samples(drive, p, st, v0, n_base, ts, ys, phases)
    impulses, impulse_work = _breakpoint_impulses(
        drive, p, st, v0, n_base, duration, breaks, ys_breaks, break_phases
    )
    energy = None
    if audit:
        energy = _audit_energies(
            p, st, motion, ts, ys, n_base, duration, breaks, impulse_work
        )
    slack = None
    if p.tension_only:
        slack = slack_intervals(drive, p, st, v0, duration, options, breaks)
    return _to_solution(
        ts, motion, jerk, p, v0, drive.end_time(v0), breaks, impulses, energy,
        result, num_steps, slack, jnp.all(followed), events,
    )


def _run_field(drive, p, st, v0, n_base: int, audit: bool):
    """The vector field of a run: the drive's, plus the audit's power channels."""

    def field(t, y, args):
        # args: the stick-slip phase (friction.py), or None.
        pp = with_phase(p, args)
        if not audit:
            return drive.vector_field(t, y, pp, st, v0)
        yb = y[:n_base]
        m = drive.motion(t, yb, pp, st, v0)
        terms = model.power_terms(pp, st, m.s, m.vs, m.x1, m.v1, m.x2, m.v2)
        omega = m.vs / p.capstan_radius
        p_in = m.torque * omega
        if p.gearbox is not None:
            p_motor = p.gearbox.motor_power(m.torque, omega)
        else:
            p_motor = p_in
        channels = [p_in] + [terms[k] for k in _AUDIT_TERMS] + [
            jnp.maximum(p_motor, 0.0),
            jnp.maximum(-p_motor, 0.0),
            p_motor - p_in,
        ]
        return jnp.concatenate([drive.vector_field(t, yb, pp, st, v0), jnp.stack(channels)])

    return field


def _integrate_run(drive, p, st, v0, duration, ts, breaks, options, audit):
    """Integrate a run: ``(result, accepted steps, states at ts, states at breaks,
    stick-slip phases at ts and at breaks (None for tanh friction), FrictionEvents or
    None)``."""
    y0 = drive.initial_state(p, st, v0)
    field = _run_field(drive, p, st, v0, y0.shape[0], audit)
    n_audit = 1 + len(_AUDIT_TERMS) + 3
    if audit:
        y0 = jnp.concatenate([y0, jnp.zeros(n_audit)])
    jumps = _solver_jumps(drive, v0, breaks) if breaks.shape[0] > 0 else None
    if p.friction_model == "stick_slip":
        grids = (ts, breaks) if breaks.shape[0] > 0 else (ts,)
        ys, phases, result, steps, events = integrate_phases(
            drive, p, st, v0, field, y0, duration, grids, options, jumps
        )
        if breaks.shape[0] > 0:
            ys_breaks, break_phases = ys[1], phases[1]
        else:
            ys_breaks, break_phases = jnp.zeros((0, y0.shape[0])), jnp.zeros((0, 2))
        return result, steps, ys[0], ys_breaks, phases[0], break_phases, events
    save = (ts, breaks) if breaks.shape[0] > 0 else ts
    sol = integrate(field, y0, 0.0, duration, save, options=options, jump_ts=jumps)
    if breaks.shape[0] > 0:
        ys, ys_breaks = sol.ys
    else:
        ys, ys_breaks = sol.ys, jnp.zeros((0, y0.shape[0]))
    steps = sol.stats["num_accepted_steps"]
    return as_results(sol.result), steps, ys, ys_breaks, None, None, None


def _observe_samples(drive, p, st, v0, n_base: int, ts, ys, phases=None):
    """Every signal at the samples: (Motion, car jerks (n, 2), law followed).

    ``phases``: each sample's stick-slip phase (n, 2), or None."""

    def observe(t, y, phase):
        pp = with_phase(p, phase)
        yb = y[:n_base]
        m, jerk = drive.observe(t, yb, pp, st, v0)
        return m, jerk, drive.law_followed(t, yb, pp, st, v0)

    return jax.vmap(observe)(ts, ys, phases)


def _breakpoint_impulses(drive, p, st, v0, n_base: int, duration, breaks, ys_breaks,
                         phases=None):
    """Torque impulses (N m s) at the breakpoints and their work (J).

    I·ΔΘ̇ from the one-sided capstan speeds. ``phases``: the stick-slip phase at each
    breakpoint (the friction there is the phase's on both sides), or None.
    """
    if breaks.shape[0] == 0:
        return jnp.zeros((0,)), jnp.zeros((0,))
    R = p.capstan_radius
    inertia = model.capstan_inertia(p)

    def impulse(tb, yb, phase):
        pp = with_phase(p, phase)
        eps = 1e-9 * (1.0 + jnp.abs(tb))
        left = drive.motion(tb - eps, yb[:n_base], pp, st, v0).vs
        right = drive.motion(tb + eps, yb[:n_base], pp, st, v0).vs
        return inertia * (right - left) / R, 0.5 * inertia * ((right / R) ** 2 - (left / R) ** 2)

    impulses, impulse_work = jax.vmap(impulse)(breaks, ys_breaks, phases)
    # A breakpoint at the very end of the run has no "after" inside the run; where
    # the law is smooth (a change of formula only, as at spline knots) the one-sided
    # difference is only a·2ε of round-off, not an impulse.
    inside = (breaks < duration) & _real_jumps(drive, v0, breaks)
    impulses = jnp.where(inside, impulses, 0.0)
    impulse_work = jnp.where(inside, impulse_work, 0.0)
    return impulses, impulse_work


def _audit_energies(p, st, motion, ts, ys, n_base: int, duration, breaks, impulse_work):
    """``Solution.energy``: the energies at the samples and the integrated terms, J."""
    kin, grav, ela = model.energies(
        p, st, motion.s, motion.vs, motion.x1, motion.v1, motion.x2, motion.v2
    )
    # Work done by each impulse, added once its time has passed. The samples at
    # t = 0 are the right limit 0+, so an impulse at t = 0 acts before the first
    # sample: its work is already in the energies at t = 0 and is not added.
    passed = (
        (ts[:, None] >= breaks[None, :])
        & (breaks[None, :] > 0)
        & (breaks[None, :] < duration)
    )
    impulse_cum = jnp.sum(jnp.where(passed, impulse_work[None, :], 0.0), axis=1)
    energy = {
        "kinetic": kin,
        "gravitational": grav,
        "elastic": ela,
        "input": ys[:, n_base] + impulse_cum,
    }
    for i, name in enumerate(_AUDIT_TERMS + _MOTOR_TERMS):
        energy[name] = ys[:, n_base + 1 + i]
    energy["dissipated"] = (
        energy["wire_damping"] + energy["car_damping"] + energy["friction"]
    )
    return energy


#: Integrated power terms of the audit (model.power_terms), J, in this order.
_AUDIT_TERMS = (
    "wire_damping",
    "car_damping",
    "friction",
    "stiffness_variation",
    "mass_transfer",
    "wire_work",
)
#: Motor-side energies, J: drawn from the supply, regenerated, and the gear loss
#: (impulsive torque at law breakpoints is counted in ``input`` only).
_MOTOR_TERMS = ("motor_drawn", "motor_regenerated", "gear_loss")


def _solver_jumps(drive, v0, breaks):
    """The breakpoints as declared to the step-size controller.

    Where the law's speed or acceleration really jumps, the breakpoint keeps its
    derivative with respect to the law's parameters: moving a discontinuity changes the
    solution (the jump term), and diffrax accounts for it through the step times. Where
    the law is smooth enough for the vector field to be continuous (a change of formula
    only, as at the knots of a spline), the breakpoint's derivative is cut: it carries
    no information, and letting it into the step times made diffrax's derivatives
    wrong by orders of magnitude (seen with FreeFormDeceleration's knots).
    """
    real = _real_jumps(drive, v0, breaks)
    return jnp.where(real, breaks, jax.lax.stop_gradient(breaks))


def _real_jumps(drive, v0, breaks):
    """Which breakpoints are real jumps of the law's speed or acceleration (a mask).

    Drives without a law: every breakpoint counts.
    """
    law = getattr(drive, "law", None)
    if law is None:
        return jnp.ones(breaks.shape, dtype=bool)
    eps = 1e-9 * (1.0 + jnp.abs(breaks))
    after = law.kinematics(breaks + eps, v0)
    before = law.kinematics(breaks - eps, v0)

    def jumps(a, b):
        return jnp.abs(a - b) > 1e-6 * (1.0 + jnp.abs(a) + jnp.abs(b))

    real = jumps(after.acceleration, before.acceleration) | jumps(after.speed, before.speed)
    return jax.lax.stop_gradient(real)


def _to_solution(
    ts, m: Motion, jerk, p, v0, end_time, breaks, impulses, energy, result, num_steps,
    slack=None, law_followed=True, friction_events=None,
):
    R = p.capstan_radius
    return Solution(
        t=ts,
        capstan_angle=m.s / R,
        capstan_speed=m.vs / R,
        capstan_acceleration=m.acc_s / R,
        car1_position=m.x1,
        car1_speed=m.v1,
        car1_acceleration=m.a1,
        car2_position=m.x2,
        car2_speed=m.v2,
        car2_acceleration=m.a2,
        wire1_tension=m.tension1,
        wire2_tension=m.tension2,
        motor_torque=m.torque,
        car1_jerk=jerk[:, 0],
        car2_jerk=jerk[:, 1],
        end_time=jnp.asarray(end_time, dtype=float),
        impulse_times=breaks,
        torque_impulses=impulses,
        energy=energy,
        result=as_results(result),
        num_steps=num_steps,
        params=p,
        initial_speed=v0,
        slack=slack,
        law_followed=jnp.asarray(law_followed),
        friction_events=friction_events,
    )


def _prepare(params, initial_speed, duration, dt_save):
    if not isinstance(params, FunicularParams):
        raise DifffunInputError(
            f"params must be a difffun.FunicularParams, got {type(params).__name__}"
        )
    try:
        duration = float(duration)
        dt_save = float(dt_save)
    except (TypeError, jax.errors.ConcretizationTypeError) as e:
        raise DifffunInputError(
            "duration and dt_save (s) must be Python numbers (they fix array shapes)"
        ) from e
    if not (duration > 0):
        raise DifffunInputError(f"duration must be > 0 s; got {duration}")
    if not (0 < dt_save <= duration):
        raise DifffunInputError(f"dt_save must be in (0, duration] s; got {dt_save}")
    v0 = jnp.asarray(initial_speed, dtype=float)
    return duration, dt_save, v0


def simulate(
    params: FunicularParams,
    initial_speed,
    drive: AbstractMotionLaw | AbstractDrive | Callable,
    *,
    duration: float = 24.0,
    dt_save: float = 0.01,
    options: SolverOptions = SolverOptions(),
    audit: bool = False,
    throw: bool = True,
) -> Solution:
    """Simulate the funicular from steady motion at ``initial_speed``.

    Args:
        params: the physical parameters (a batch only under ``jax.vmap``).
        initial_speed: v0, m/s (positive: car 1 up, car 2 down).
        drive: a motion law imposed on the capstan rim RΘ (an ideal speed-controlled
            drive), a motor-torque function ``f(t, CapstanState, params) -> N m``, or
            any :class:`~difffun.AbstractDrive` such as :class:`~difffun.Planner`.
        duration: length of the run, s.
        dt_save: sampling interval of the returned signals, s (the solver's own steps
            are adaptive and independent of it).
        options: tolerances, solver and step limits (:class:`~difffun.SolverOptions`).
        audit: also integrate the energy terms of the power balance
            (``Solution.energy``).
        throw: raise on a solver failure. With ``False`` a failure is a value
            (``Solution.ok``); use that under ``vmap`` so one bad member does not take
            the batch down.

    Returns:
        A :class:`~difffun.Solution`.

    Raises:
        DifffunInputError: bad parameters or scenario (eagerly; an equinox runtime
            error with the same message under jit).
        SimulationError: the solver failed and ``throw`` is true.
    """
    duration, dt_save, v0 = _prepare(params, initial_speed, duration, dt_save)
    drive = as_drive(drive)
    n = _n_samples(duration, dt_save)
    # Before the sample grid is allocated (1e9 samples would be 8 GB of times alone);
    # integrate() checks again with the breakpoints' grid added.
    check_saved_samples(n, options.max_samples, t1=duration, field="duration")
    if _is_concrete((params, v0, drive)):
        # Eager: raise the documented DifffunInputError before compiling anything, and
        # a SimulationError (not an equinox runtime error) if the solve fails.
        p, v0c, _ = check_scenario(params, v0, drive, duration)
        _check_breakpoints_ascending(drive, v0c)
        sol = programs.call(
            "simulate", _run_checked, p, v0c, drive, duration, n, options, audit
        )
        if throw:
            raise_if_failed(None, sol.result)
        if not bool(np.all(np.asarray(sol.law_followed))):
            warnings.warn(
                "the law needs a wire force below the tension-only floor "
                f"({float(model.tension_floor(params)):g} N, a quarter of "
                "slack_force_scale) at some sample: the wire would have to push, so "
                "the car does not follow the law there (Solution.law_followed is "
                "False); use a gentler law or linear wires (tension_only=False)",
                LawNotFollowedWarning,
                stacklevel=2,
            )
        return sol
    return _run(params, v0, drive, duration, n, options, audit, throw)


def planner_algebraic(wire_damping) -> bool:
    """Whether the planner takes its algebraic form (σw = 0, no capstan ODE): when the
    wire damping (N s/m; one value or every value of a batch) is concretely 0. Under
    jit, where the value is not known, False (the ODE form). The one place the choice
    is made (``plan``, ``Scenario.drive`` and ``sweep``)."""
    # numpy, not jnp: under an outer jit a jnp comparison of a concrete (closed over)
    # value is staged into the trace and cannot be read as a bool.
    return _is_concrete(wire_damping) and bool(np.all(np.asarray(wire_damping) == 0))


def plan(
    params: FunicularParams,
    initial_speed,
    law: AbstractMotionLaw,
    *,
    car: int = 1,
    duration: float = 24.0,
    dt_save: float = 0.01,
    options: SolverOptions = SolverOptions(),
    algebraic: bool | None = None,
    audit: bool = False,
    throw: bool = True,
) -> Solution:
    """The paper's planner: impose ``law`` on car ``car`` and solve for the capstan.

    Integrates the capstan's first-order ODE together with the other car, then gets the
    torque M = I·Θ̈ + R·(T1 − T2) (model.md, "Ways to drive the capstan", 3). This is
    :func:`simulate` with the :class:`~difffun.Planner` drive: the same compiled
    machinery and model functions.

    Args:
        law: the imposed law x_car(t) (any :class:`~difffun.AbstractMotionLaw`).
        car: 1 or 2.
        algebraic: use the algebraic capstan law of σw = 0. ``None`` chooses it when
            ``params.wire_damping`` is concretely 0 (under jit, where the value is not
            known, ``None`` means the ODE form).
        Other arguments as for :func:`simulate`.

    Returns:
        A :class:`~difffun.Solution`. Where the law's acceleration jumps, the capstan
        speed jumps: ``motor_torque`` holds the regular part and
        ``Solution.torque_impulses`` the impulse (N m s) at each breakpoint.

    Raises:
        As :func:`simulate`.
    """
    if car not in (1, 2):
        raise DifffunInputError(f"car must be 1 or 2; got {car!r}")
    if not isinstance(law, AbstractMotionLaw):
        raise DifffunInputError(
            f"plan needs a motion law (difffun.AbstractMotionLaw); got {type(law).__name__}"
        )
    if algebraic is None:
        algebraic = planner_algebraic(getattr(params, "wire_damping", None))
    return simulate(
        params,
        initial_speed,
        Planner(law, car=car, algebraic=bool(algebraic)),
        duration=duration,
        dt_save=dt_save,
        options=options,
        audit=audit,
        throw=throw,
    )
