"""What a sweep's compiled chunk computes for one point, shared by both engines: the
static plan, a point's scenario, status codes, the sampled signals and their
maxima, the core engine's point (``vmap`` of :func:`~difffun.simulate`), and the
constants of the sweep."""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp

from .. import _objectives as objectives
from .._engine.drives import AbstractDrive, field_and_motion
from .._engine.simulate import scenario_checks, simulate
from .._engine.solve import SolverOptions
from .._errors import RESULTS, SCENARIO_CHECKS
from .._objectives import metrics as core_metrics
from .._plant import model
from .._plant.params import FunicularParams
from .._scenario import Scenario
from .peaks import signal_fields

#: Metrics whose worst value is the smallest (the others: the largest).
WORST_IS_MIN: tuple[str, ...] = ("wire1_min_tension", "wire2_min_tension")

#: Adaptive fast engine: at most this many output samples fall inside one solver step
#: (a longer step is clipped to the K-th pending sample). Every step interpolates K
#: samples for every member, so K trades clipped steps against wasted slots; 16 was
#: the fastest of 8/12/16/24/32 for dt_save = 0.01 s at rtol = 1e-6 on 2 CPU cores.
SAMPLES_PER_STEP = 16

#: The core engine's sample interval when :func:`sweep` is given ``dt_save=None``
#: (the fast engine then takes its peaks along the steps instead), s.
CORE_DT_SAVE = 0.01

DISPATCHES: tuple[str, ...] = ("per_device", "spmd")
"""How :func:`sweep` runs a chunk on several devices (public as
``difffun.SWEEP_DISPATCHES``): ``"per_device"`` (default; bit-identical across
device counts, one compile per device) or ``"spmd"`` (one ``shard_map`` program, one
compile; agrees to ~1e-11 relative)."""

#: The chunk functions' status codes: a point's :class:`~difffun.RESULTS` member as its
#: index in this table (by name). A solver failure not named here is ``"nonfinite"``,
#: as a failed fixed step is. The ``status`` column shows ``"ok"``, the name, or
#: ``"invalid:<name>"`` for a scenario check.
_STATUS_NAMES: tuple[str, ...] = (
    "successful",
    "max_steps_reached",
    "dt_min_reached",
    "nonfinite",
    *SCENARIO_CHECKS,
)
_FIRST_CHECK = _STATUS_NAMES.index(SCENARIO_CHECKS[0])  # codes >= this: infeasible
_OTHER_FAILURE = _STATUS_NAMES.index("nonfinite")

_LENGTHS = ("wire_length_1", "wire_length_2")


# ------------------------------------------------------------------------------------
# Static description of one compiled chunk


class _Plan(eqx.Module):
    """Everything that fixes the compiled chunk (all static, hashable)."""

    engine: str = eqx.field(static=True)
    on: str = eqx.field(static=True)
    algebraic: bool = eqx.field(static=True)
    duration: float = eqx.field(static=True)
    n_samples: int = eqx.field(static=True)
    options: SolverOptions = eqx.field(static=True)
    metrics: tuple[str, ...] = eqx.field(static=True)
    param_names: tuple[str, ...] = eqx.field(static=True)
    law_names: tuple[str, ...] = eqx.field(static=True)
    speed: bool = eqx.field(static=True)
    samples_per_step: int = eqx.field(static=True)
    along_steps: bool = eqx.field(static=True)  # peaks along the steps, no samples


def _drive(plan: _Plan, p, v0, law) -> AbstractDrive:
    return Scenario(p, v0, law, on=plan.on).drive(plan.algebraic)


def _point(plan: _Plan, base: tuple, values: dict):
    """(params, v0, law) of one point: the base with the swept values put in."""
    params, v0, law = base
    if plan.param_names:
        params = dataclasses.replace(params, **{n: values[n] for n in plan.param_names})
    if plan.speed:
        v0 = values["initial_speed"]
    if plan.law_names:
        fields = [n[len("law.") :] for n in plan.law_names]
        law = eqx.tree_at(
            lambda lw: [getattr(lw, f) for f in fields],
            law,
            [jnp.asarray(values[n], dtype=float) for n in plan.law_names],
        )
    return params, jnp.asarray(v0, dtype=float), law


# ------------------------------------------------------------------------------------
# Per-point status: RESULTS members as codes


def _status_code(result) -> jax.Array:
    """The status code (int32) of a :class:`~difffun.RESULTS` member: its index in
    :data:`_STATUS_NAMES`."""
    code = jnp.asarray(_OTHER_FAILURE, dtype=jnp.int32)
    for i, name in reversed(list(enumerate(_STATUS_NAMES))):
        code = jnp.where(result == getattr(RESULTS, name), jnp.int32(i), code)
    return code


def _status_name(code: int) -> str:
    """The ``status`` column's text of a status code."""
    name = _STATUS_NAMES[code]
    if code >= _FIRST_CHECK:
        return "invalid:" + name
    return "ok" if name == "successful" else name


def _scenario_status(plan: _Plan, base: tuple, values: dict):
    """The status code of :func:`~difffun.scenario_checks` at one point: its first
    failing check's member, or ``successful``.

    The very checks of :func:`difffun.check_scenario` (after the per-field checks,
    which :func:`sweep` makes eagerly), as a value per point, so that an infeasible
    point is reported rather than failing the whole batch.
    """
    p, v0, law = _point(plan, base, values)
    checks, _ = scenario_checks(p, v0, _drive(plan, p, v0, law), plan.duration)
    result = RESULTS.successful
    for bad, member in reversed(checks):  # the first failing check wins
        result = RESULTS.where(bad, member, result)
    return _status_code(result)


# ------------------------------------------------------------------------------------
# Metrics from samples: the core's own definitions


def _needs_samples(names) -> bool:
    """Whether any metric needs the sampled trajectory (stop distances need only the
    final state)."""
    return any(not n.endswith("_stop_distance") for n in names)


class _Sampled(eqx.Module):
    """The signals :func:`difffun.metrics` reads, at the samples of one run."""

    t: jax.Array
    car1_position: jax.Array
    car2_position: jax.Array
    car1_acceleration: jax.Array
    car2_acceleration: jax.Array
    car1_jerk: jax.Array
    car2_jerk: jax.Array
    wire1_tension: jax.Array
    wire2_tension: jax.Array
    motor_torque: jax.Array
    end_time: jax.Array
    car1_final_speed: jax.Array
    car2_final_speed: jax.Array


def _sample_maxima(s: _Sampled, names) -> dict:
    """The maxima of :func:`difffun.metrics`' operands over the samples
    (``difffun._objectives.metric_operands``; ``finish_metrics`` makes the metrics of
    them), every maximum taken in one variadic ``lax.reduce`` so that XLA computes the
    observed signals once for every metric instead of once per metric: 2.3x less work
    for all 13 (measured on CPU)."""
    ops = objectives.metric_operands(s, names)
    keys = list(ops)
    maxima = {}
    if keys:
        vals = jax.lax.reduce(
            tuple(ops[k] for k in keys),
            tuple(jnp.asarray(-jnp.inf, dtype=ops[k].dtype) for k in keys),
            lambda a, b: tuple(jnp.maximum(x, y) for x, y in zip(a, b, strict=True)),
            (ops[keys[0]].ndim - 1,),
        )
        maxima = dict(zip(keys, vals, strict=True))
    return maxima



class _Lane(eqx.Module):
    """One point's scenario inside the fast engine (recomputed where needed; cheap)."""

    p: FunicularParams
    v0: jax.Array
    drive: AbstractDrive
    st: model.Statics
    one: jax.Array = 1.0  # the point's entry of the column _ONE where there is one

    def materialise(self, x):
        """``x`` itself, bit for bit (x / 1.0), computed in one kernel that its
        readers load (see :data:`_ONE`)."""
        return x / self.one

    def field(self, t, y):
        d = self.drive.vector_field(t, jnp.stack(y), self.p, self.st, self.v0)
        return tuple(d[i] for i in range(len(y)))

    def field_and_motion(self, t, y):
        """The field as :meth:`field` and the drive's :class:`Motion` at (t, y)."""
        d, m = field_and_motion(self.drive, t, jnp.stack(y), self.p, self.st, self.v0)
        return tuple(d[i] for i in range(len(y))), m


#: The key of a column of ones among the swept values of a fast-engine sweep with
#: peaks along the steps (``batch._execute`` adds it), for :meth:`_Lane.materialise`.
#: XLA:CPU copies a chain of cheap elementwise operations into every kernel that
#: reads its result; a division is not copied, and a division by a per-point 1.0
#: that the compiler cannot fold (a runtime argument, not a constant) makes the chain
#: one kernel whose output its readers load. The signals' rates at a step end (one
#: JVP of the drive's motion) were computed again in each of the estimates that read
#: them; materialised, all 13 metrics ran at 0.53x and 0.55x the stop-only rate
#: against 0.47x and 0.43x (bench_batch_metrics.json and _before). A scalar 1.0 does
#: not do: XLA turns a division by a broadcast scalar into a multiplication, which it
#: copies again. Without the column (nothing swept) the division is by the constant
#: 1.0, which XLA removes.
_ONE = "__one__"


def _lane(plan: _Plan, base: tuple, values: dict) -> _Lane:
    p, v0, law = _point(plan, base, values)
    return _Lane(p, v0, _drive(plan, p, v0, law), model.initial_statics(p, v0),
                 values.get(_ONE, 1.0))


def _shared_time(plan: _Plan) -> bool:
    """Fixed steps whose grid no swept value can move: t is one scalar for the chunk."""
    return plan.options.fixed_dt is not None and not plan.law_names and not plan.speed


def _slots(plan: _Plan) -> int:
    """Sample rows written per step (0: only the final state is needed)."""
    if plan.along_steps or not _needs_samples(plan.metrics):
        return 0
    if plan.options.fixed_dt is None:
        return plan.samples_per_step
    spacing = plan.duration / (plan.n_samples - 1)
    # Samples in a half-open interval of length fixed_dt: at most this many.
    return int(math.floor(float(plan.options.fixed_dt) / spacing + 1e-9)) + 1



def _final_signals(lane, y, duration) -> _Sampled:
    """The signals of the stop metrics from the state at the end of the run."""
    m_end = lane.drive.motion(
        jnp.asarray(duration), jnp.stack(y), lane.p, lane.st, lane.v0
    )
    zero = jnp.zeros((1,))
    return _Sampled(
        t=jnp.asarray([duration]),
        car1_position=m_end.x1[None],
        car2_position=m_end.x2[None],
        car1_acceleration=zero,
        car2_acceleration=zero,
        car1_jerk=zero,
        car2_jerk=zero,
        wire1_tension=zero,
        wire2_tension=zero,
        motor_torque=zero,
        end_time=jnp.asarray(lane.drive.end_time(lane.v0), dtype=float),
        car1_final_speed=m_end.v1,
        car2_final_speed=m_end.v2,
    )


def _observe(drive, p, st, v0, ts, ys) -> _Sampled:
    """Every signal the metrics read, at the samples: as ``simulate`` observes them.

    ``ys`` is a tuple of per-component sample arrays (kept apart so that XLA never
    materialises a (samples, state) array of structs).
    """

    m, jerk = jax.vmap(lambda t, *y: drive.observe(t, jnp.stack(y), p, st, v0))(ts, *ys)
    return _Sampled(
        t=ts,
        **signal_fields(m, jerk),
        end_time=jnp.asarray(drive.end_time(v0), dtype=float),
        car1_final_speed=m.v1[-1],
        car2_final_speed=m.v2[-1],
    )


def _core_point(plan: _Plan, base: tuple, values: dict):
    """Metrics of one point through simulate()/plan() (the reference engine)."""
    p, v0, law = _point(plan, base, values)
    dt_save = plan.duration / (plan.n_samples - 1)
    kwargs = dict(
        duration=plan.duration, dt_save=dt_save, options=plan.options, throw=False
    )
    sol = simulate(p, v0, _drive(plan, p, v0, law), **kwargs)
    ms = core_metrics(sol)
    status = _status_code(sol.result)
    ok = status == 0
    out = {k: jnp.where(ok, ms[k], jnp.nan) for k in plan.metrics}
    out["status"] = status
    out["num_steps"] = sol.num_steps.astype(jnp.int32)
    return out
