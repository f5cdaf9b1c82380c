"""Event-exact stick–slip friction (``friction_model = "stick_slip"``, issue 14).

Each car whose motion is integrated is, at every instant, in one of three phases:

* sliding forwards (+1) or backwards (−1): the friction is −μ·N·(±1), constant;
* stuck (0): its speed is exactly zero and stays so; stiction holds it with whatever
  force f the rest of the system puts on it (wire, gravity, damping), as long as
  |f| ≤ μ_s·N.

In a phase the vector field is smooth, so the run is a sequence of ordinary solves.
A phase ends at a ``diffrax.Event`` (a root of a smooth function of the state, found
with a Newton root finder on the solver's dense interpolant):

* a sliding car's speed reaches zero (σ·v crosses zero): it sticks if |f| ≤ μ_s·N
  there, else it slides on in the direction of f;
* a stuck car's holding force leaves the band (μ_s·N − |f| crosses zero): it breaks
  away in the direction of f.

Both cars' conditions are watched as one, their minimum, whose root is the first
transition; a bisection on the step's interpolant finds it. The next solve starts at
the event time from the state there (a car that sticks has
its speed set to its exact value, 0). The event time is found by root finding with
implicit differentiation, so derivatives of the solution flow through every
transition time. The segments run in a ``lax.scan`` of ``max_friction_events + 1``
steps, each skipped once the run has reached its end (a forward run pays only for the
phases it has; reverse mode works because the loop length is static). A run that
needs more transitions is reported as ``RESULTS.friction_events_exhausted``.

A car whose motion the drive imposes (the planner's car) is not evented: its
friction is −μ·N·sign(v) of its law.
"""

from __future__ import annotations

import dataclasses

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array

from .._errors import RESULTS, as_results
from .._plant import model
from .solve import integrate

__all__ = ["FrictionEvents", "with_phase", "integrate_phases"]


class FrictionEvents(eqx.Module):
    """The stick/slip transitions of a ``friction_model = "stick_slip"`` run.

    Attributes:
        time: shape (max_friction_events,): when each transition happened, s; ``inf``
            after the last.
        phase: shape (max_friction_events, 2): each car's phase after it (+1 / −1
            sliding forwards / backwards, 0 stuck, 2 to 4 a car whose motion is
            imposed).
        acceleration_jump: shape (max_friction_events, 2): the step in each car's
            acceleration at the transition, m/s² (after minus before; 0 for a car
            whose phase did not change). Friction steps at every stick and
            breakaway, so the jerk there is a Dirac of this weight, which the sampled
            ``car*_jerk`` (the regular part) does not show.
        count: the number of transitions.
    """

    time: Array
    phase: Array
    acceleration_jump: Array
    count: Array

    def largest_jump(self):
        """The largest |acceleration step| at a transition over both cars, m/s²."""
        return jnp.max(jnp.abs(self.acceleration_jump), initial=0.0)


class _Bracketing(optx.Bisection):
    """Bisection that stops on the bracket's width alone.

    optimistix's also waits for |condition| < atol, which never comes where the
    condition jumps across zero inside a step (an imposed law whose speed crosses
    zero flips its car's friction, stepping the planner's wire force); there the
    transition is at the jump, which the bracket pins to its width. At a smooth root
    the two criteria agree."""

    def terminate(self, fn, y, args, options, state, tags):
        del fn, args, options, tags
        width = jnp.abs(state.lower - state.upper)
        return width < self.atol + self.rtol * jnp.abs(y), optx.RESULTS.successful


def with_phase(p, phase):
    """``p`` with ``friction_phase`` set (the codes of :mod:`difffun._plant.model`);
    ``p`` itself for ``phase=None`` (smooth friction, or no phase known)."""
    return p if phase is None else dataclasses.replace(p, friction_phase=phase)


def _free_cars(drive):
    return tuple(car for car in (1, 2) if drive.speed_index(car) is not None)


def initial_phase(drive, p, st, v0, y0):
    """Each car's phase at t = 0: sliding with the sign of its speed in ``y0``, or (at
    rest) stuck if stiction can hold it, else sliding in the direction of its force.
    An imposed car's code carries the sign of v0 (its friction while the law holds it
    at rest)."""
    sigma = jnp.sign(v0)
    codes = [model.IMPOSED + sigma, model.IMPOSED + sigma]
    forces = _car_forces(drive, p, st, v0, 0.0, y0, None)
    mus = p.static_friction_coefficient
    for car in _free_cars(drive):
        f, n = forces[car - 1]
        v = y0[drive.speed_index(car)]
        at_rest = jnp.where(jnp.abs(f) <= mus * n, model.STUCK, jnp.sign(f))
        codes[car - 1] = jnp.where(v != 0, jnp.sign(v), at_rest)
    return jnp.stack([jnp.asarray(c, dtype=float) for c in codes])


def _car_forces(drive, p, st, v0, t, y, phase):
    """((f1, n1), (f2, n2)): each car's non-friction and normal force at (t, y), N."""
    pp = with_phase(p, phase)
    s, vs, x1, v1, x2, v2 = drive.bodies(t, y, pp, st, v0)
    f1, f2, n1, n2, _, _ = model.car_forces(pp, st, s, vs, x1, v1, x2, v2)
    return (f1, n1), (f2, n2)


def _accelerations(drive, p, st, v0, t, y, phase):
    pp = with_phase(p, phase)
    s, vs, x1, v1, x2, v2 = drive.bodies(t, y, pp, st, v0)
    a1, a2, _, _ = model.car_accelerations(pp, st, s, vs, x1, v1, x2, v2)
    return jnp.stack([a1, a2])


def _conditions(drive, p, st, v0, n_base: int, t, y, phase):
    """Each free car's transition condition (stacked), crossing zero downwards at
    its transition.

    Sliding: σ·v (m/s; the car stops). Stuck: 1 − |f|/(μ_s·N) (the holding force
    leaves the band; |f| is smooth near the root, where it is μ_s·N > 0).
    The event watches the least over the cars; diffrax fires on a crossing from > 0
    to ≤ 0 between two steps.
    """
    yb = y[:n_base]
    forces = _car_forces(drive, p, st, v0, t, yb, phase)
    out = []
    for car in _free_cars(drive):
        f, n = forces[car - 1]
        code = phase[car - 1]
        v = yb[drive.speed_index(car)]
        band = p.static_friction_coefficient * n
        # A car that has just broken away (its speed exactly 0, as a transition sets
        # it) has not stopped again: 1, not 0, so that the minimum over the cars
        # starts positive and the other car's crossing in the phase's first step is
        # seen.
        sliding = jnp.where(code * v == 0, 1.0, code * v)
        out.append(jnp.where(code == model.STUCK, 1.0 - jnp.abs(f) / band, sliding))
    return jnp.stack(out)


def _transition(drive, p, st, v0, n_base: int, t, y, phase, fired):
    """The phases and state after the transitions ``fired`` (one flag per free car).

    A sliding car that stops sticks if |f| ≤ μ_s·N, else slides on in the direction
    of f; a stuck car breaks away in the direction of f."""
    forces = _car_forces(drive, p, st, v0, t, y[:n_base], phase)
    mus = p.static_friction_coefficient
    new = phase
    for hit, car in zip(fired, _free_cars(drive), strict=True):
        f, n = forces[car - 1]
        code = phase[car - 1]
        after = jnp.where(
            code == model.STUCK,
            jnp.sign(f),
            jnp.where(jnp.abs(f) <= mus * n, model.STUCK, jnp.sign(f)),
        )
        new = new.at[car - 1].set(jnp.where(hit, after, code))
        i = drive.speed_index(car)
        # The car stopped (or starts from rest): its speed is exactly 0 here.
        y = y.at[i].set(jnp.where(hit, 0.0, y[i]))
    return y, new


def integrate_phases(drive, p, st, v0, field, y0, duration, grids, options, jump_ts):
    """Integrate a stick–slip run phase by phase (see the module docstring).

    Args:
        field: the run's vector field ``f(t, y, phase)``.
        y0: the state at t = 0 (the drive's, plus any audit channels after it).
        grids: a tuple of sorted time grids (s) to save the state at.
        jump_ts: the drive's discontinuity times for the step-size controller, or
            None.

    Returns:
        ``(ys, phases, result, num_steps, events)``: per grid the states (n, dim) and
        each car's phase at its times (n, 2) (the right limit where a sample falls on
        a transition), the :class:`~difffun.RESULTS` member, the accepted steps of
        all solves, and the :class:`FrictionEvents`.
    """
    n_base = drive.initial_state(p, st, v0).shape[0]
    cars = _free_cars(drive)
    n_events = options.max_friction_events

    def conditions(t, y, phase):
        return _conditions(drive, p, st, v0, n_base, t, y, phase)

    # One scalar condition, the least of the cars': it crosses zero at the first
    # car's transition, and a bracketing root finder (bisection on the step's
    # interpolant) finds it whatever the shape of the conditions inside the step.
    event = diffrax.Event(
        lambda t, y, args, **kwargs: jnp.min(conditions(t, y, args)),
        # flip=True: every condition falls from > 0 at the step's start to ≤ 0 at
        # its end (and so does diffrax's stand-in for a member without an event under
        # vmap, whose root is the step's end: optimistix's sign check would refuse it).
        root_finder=_Bracketing(rtol=1e-12, atol=1e-12, flip=True),
        direction=False,
    )

    def pending(t, y, phase):
        """Transitions already due at the start of a phase: a second car whose
        condition crossed in the same solver step as the event's (diffrax reports
        only the first), or a car starting outside its phase at t = 0."""
        fired = list(conditions(t, y, phase) < 0)
        return _transition(drive, p, st, v0, n_base, t, y, phase, fired)

    phase0 = initial_phase(drive, p, st, v0, y0[:n_base])
    y0, phase0 = pending(jnp.zeros(()), y0, phase0)
    outs0 = tuple(jnp.full((g.shape[0], y0.shape[0]), jnp.inf) for g in grids)
    phases0 = tuple(jnp.broadcast_to(phase0, (g.shape[0], 2)) for g in grids)
    carry0 = (
        jnp.zeros(()), y0, phase0, jnp.zeros((), bool), RESULTS.successful,
        outs0, phases0, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32),
    )
    no_event = (jnp.asarray(jnp.inf), jnp.zeros(2), jnp.zeros(2))

    def run(carry):
        t, y, phase, _, result, outs, phases, steps, count = carry
        sol = integrate(
            field, y, t, duration, tuple(jnp.clip(g, t, duration) for g in grids),
            phase, options=options, jump_ts=jump_ts, event=event, save_final=True,
        )
        *ys, y_end = sol.ys
        t_end, y_end = sol.ts[-1][0], y_end[0]
        outcome = as_results(sol.result)
        hit = outcome == RESULTS.event_occurred
        failed = ~hit & (outcome != RESULTS.successful)
        outs = tuple(
            jnp.where((g >= t)[:, None], yk, o) for g, yk, o in zip(grids, ys, outs)
        )
        phases = tuple(
            jnp.where((g >= t)[:, None], phase[None, :], ph)
            for g, ph in zip(grids, phases)
        )
        # The car whose condition is the root (the least at the event time).
        first = jnp.argmin(conditions(t_end, y_end, phase))
        fired = [(first == k) & hit for k in range(len(cars))]
        y_new, phase_new = _transition(
            drive, p, st, v0, n_base, t_end, y_end, phase, fired
        )
        y_new, phase_new = pending(t_end, y_new, phase_new)
        before = _accelerations(drive, p, st, v0, t_end, y_end[:n_base], phase)
        after = _accelerations(drive, p, st, v0, t_end, y_new[:n_base], phase_new)
        jump = jnp.where(phase_new != phase, after - before, 0.0)
        result = RESULTS.where(failed, outcome, result)
        log = (jnp.where(hit, t_end, jnp.inf), phase_new, jnp.where(hit, jump, 0.0))
        new = (
            t_end, y_new, phase_new, ~hit, result, outs, phases,
            steps + sol.stats["num_accepted_steps"].astype(jnp.int32),
            count + hit.astype(jnp.int32),
        )
        return new, log

    def segment(carry, _):
        done = carry[3]
        return jax.lax.cond(done, lambda c: (c, no_event), run, carry)

    carry, log = jax.lax.scan(segment, carry0, None, length=n_events + 1)
    _, _, _, done, result, outs, phases, steps, count = carry
    result = RESULTS.where(
        ~done & (result == RESULTS.successful), RESULTS.friction_events_exhausted, result
    )
    times, phase_log, jumps = log
    events = FrictionEvents(
        time=times[:n_events], phase=phase_log[:n_events],
        acceleration_jump=jumps[:n_events], count=jnp.minimum(count, n_events),
    )
    return outs, phases, result, steps, events
