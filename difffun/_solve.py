"""The one place where difffun calls ``diffrax.diffeqsolve``.

Every system (the funicular's three drive modes, the planner, the gantry crane) builds a
vector field and hands it here, so tolerances, solver choice, step limits, declared
discontinuities and failure reporting behave the same everywhere.
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax.numpy as jnp

from ._errors import SimulationError

__all__ = ["SolverOptions", "integrate", "failure_message", "raise_if_failed"]


class SolverOptions(eqx.Module):
    """How to integrate. All fields are static: changing them recompiles.

    Attributes:
        rtol: relative tolerance of the adaptive step-size controller.
        atol: absolute tolerance (in the state's SI units: m, m/s, rad).
        solver: any diffrax solver; ``diffrax.Tsit5()`` by default. For the planner with a
            very small wire damping (stiff, time constant σw/k) use ``diffrax.Kvaerno5()``.
        max_steps: the most steps the solver may take before the run is reported failed.
        dt0: first step size in s; ``None`` lets diffrax choose.
        fixed_dt: if set, take constant steps of this size (s) instead of adaptive ones.
            Useful for batches, where the slowest member would otherwise set the pace.
        adjoint: how reverse-mode gradients go through the solve; any diffrax adjoint.
            ``None`` (default) is diffrax's ``RecursiveCheckpointAdjoint()``: memory
            grows only logarithmically with the steps, at the cost of recomputation.
            ``RecursiveCheckpointAdjoint(checkpoints=n)`` with n ≥ the steps taken
            recomputes nothing (about 1.5× faster here, memory ∝ n: mind batches).
            ``diffrax.ForwardMode()`` with ``jax.jacfwd`` is the fastest for the
            ~20 parameters of a funicular (see experiments/bench_simulate.py).
    """

    rtol: float = eqx.field(static=True, default=1e-8)
    atol: float = eqx.field(static=True, default=1e-8)
    solver: diffrax.AbstractSolver = eqx.field(static=True, default=diffrax.Tsit5())
    max_steps: int = eqx.field(static=True, default=100_000)
    dt0: float | None = eqx.field(static=True, default=None)
    fixed_dt: float | None = eqx.field(static=True, default=None)
    adjoint: diffrax.AbstractAdjoint | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        if not (self.rtol > 0 and self.atol > 0):
            raise ValueError("rtol and atol must be > 0 (dimensionless / SI units)")
        if self.max_steps < 1:
            raise ValueError("max_steps must be a positive integer")
        if self.fixed_dt is not None and not self.fixed_dt > 0:
            raise ValueError("fixed_dt must be > 0 s, or None for adaptive steps")


def integrate(
    vector_field,
    y0,
    t0,
    t1,
    ts,
    args=None,
    *,
    options: SolverOptions = SolverOptions(),
    jump_ts=None,
    dense: bool = False,
    event: diffrax.Event | None = None,
) -> diffrax.Solution:
    """Solve ``dy/dt = vector_field(t, y, args)`` from ``t0`` to ``t1``.

    Args:
        vector_field: ``f(t, y, args) -> dy/dt`` (any pytree ``y``).
        y0: initial state.
        t0, t1: start and end time, s.
        ts: the times at which to save the state, s (a sorted array), or a tuple of
            such arrays; then ``sol.ys`` is a tuple with one entry per array. ``None``
            saves the final state only.
        args: passed through to ``vector_field``.
        options: tolerances, solver and limits.
        jump_ts: known discontinuity times of the vector field (s), for instance the end
            of a stopping law. They are declared to the step-size controller, which
            steps exactly onto them and restarts FSAL there.
        dense: also keep the dense interpolant (``sol.evaluate``).
        event: a ``diffrax.Event`` that ends the solve early (see _slack.py).

    Returns:
        The ``diffrax.Solution``, with ``throw=False``: a failed solve is a value. Use
        :func:`raise_if_failed` to turn it into an error.
    """
    term = diffrax.ODETerm(vector_field)
    if options.fixed_dt is not None:
        controller = diffrax.ConstantStepSize()
        dt0 = options.fixed_dt
        max_steps = options.max_steps
    else:
        controller = diffrax.PIDController(rtol=options.rtol, atol=options.atol)
        if jump_ts is not None:
            controller = diffrax.ClipStepSizeController(
                controller, jump_ts=jnp.atleast_1d(jnp.asarray(jump_ts, dtype=float))
            )
        dt0 = options.dt0
        max_steps = options.max_steps
    return diffrax.diffeqsolve(
        term,
        options.solver,
        t0=t0,
        t1=t1,
        dt0=dt0,
        y0=y0,
        args=args,
        saveat=_saveat(ts, dense),
        stepsize_controller=controller,
        max_steps=max_steps,
        event=event,
        adjoint=(
            diffrax.RecursiveCheckpointAdjoint()
            if options.adjoint is None
            else options.adjoint
        ),
        throw=False,
    )


def _saveat(ts, dense: bool) -> diffrax.SaveAt:
    if ts is None:
        return diffrax.SaveAt(t1=True, dense=dense)
    if isinstance(ts, tuple):
        return diffrax.SaveAt(
            subs=tuple(diffrax.SubSaveAt(ts=t) for t in ts), dense=dense
        )
    return diffrax.SaveAt(ts=ts, dense=dense)


_MESSAGES = {
    "max_steps_reached": (
        "the ODE solver hit max_steps before the end of the run: raise max_steps "
        "(SolverOptions(max_steps=...)), loosen rtol/atol, or check that the "
        "parameters are physical"
    ),
    "dt_min_reached": "the ODE solver's step size collapsed: the problem is too stiff "
    "for this solver; try solver=diffrax.Kvaerno5()",
    "nonfinite": "the simulation produced NaN or inf: a wire may have reached zero "
    "length, or a parameter is unphysical",
}


def failure_message(result) -> str:
    """A user-facing sentence for a concrete ``diffrax.RESULTS`` value."""
    for name, item in diffrax.RESULTS._name_to_item.items():
        if result == item:
            if name == "successful":
                return ""
            return _MESSAGES.get(name, f"the ODE solver failed ({name})")
    return "the ODE solver failed"


def raise_if_failed(x, result, what: str = "simulation"):
    """Return ``x``; raise a clear error if ``result`` is not successful.

    Eagerly this raises :class:`~difffun.SimulationError`; under jit it is an
    ``eqx.branched_error_if`` with the same messages.
    """
    names = list(diffrax.RESULTS._name_to_item)
    msgs = [
        f"{what} failed: " + _MESSAGES.get(n, f"the ODE solver failed ({n})")
        for n in names
    ]
    index = result._value
    import jax

    if not isinstance(index, jax.core.Tracer):
        if bool(jnp.any(index != diffrax.RESULTS.successful._value)):
            bad = int(jnp.max(index))
            raise SimulationError(msgs[bad])
        return x
    return eqx.branched_error_if(
        x, index != diffrax.RESULTS.successful._value, index, msgs
    )
