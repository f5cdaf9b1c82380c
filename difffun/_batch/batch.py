"""Scenario sweeps at scale: chunked, vmapped, sharded batches of metrics-only runs.

:func:`sweep` runs one :class:`~difffun.Scenario` over many parameter sets (a grid or a
list) and returns a :class:`SweepTable`: the swept values, ``ok`` and the requested
metrics per point. Points go in chunks through one compiled function; each chunk is
put on a 1-D device mesh (``NamedSharding(mesh, P("points"))``, the chunk padded to a
multiple of the device count) and vmapped on each device.

Dispatch (``sweep(..., dispatch=...)``): how the devices run their shards.

* ``"per_device"`` (the default): every device runs the same single-device program
  on its shard of the chunk (one compile of one HLO module per device, not an SPMD
  program), and the shards of the results are assembled into arrays with the chunk's
  ``NamedSharding`` (``jax.make_array_from_single_device_arrays``). A sweep's results
  are then bit-identical whatever the number of devices, for the same points per
  device. Costs N compiles for N devices (once per process, cached).
* ``"spmd"``: JAX's own SPMD engine: ``jax.shard_map`` over the mesh, the points split
  on its axis and the base replicated, compiled once by XLA's SPMD partitioner for
  every device of every process. The partitioner's pipeline orders XLA's passes
  differently from the single-device one, so floating-point re-associations land
  elsewhere: results agree with a one-device sweep to ~1e-11 relative (peak
  accelerations, differences of large tensions; jerks to ~4e-10, residual amplitudes
  to a few ulp of the car position; measured with 10 ms samples), not bit for bit.
  With the default peaks along the steps a last-bit difference also moves the next
  steps: car 2's stop distance to 1.6e-10 relative and its 0.8 um residual amplitude
  to 1.4e-8 m on the same 13 points (tests/test_batch_sweep.py). One compile, and on
  2 CPU devices 7-13% more sims/s than ``"per_device"`` (1024 points of the forward
  stop).

Engines. Peaks (every metric but the stop distances) are taken along the fast
engine's steps by default (``dt_save=None``), or over samples every ``dt_save`` s,
exactly as :func:`difffun.metrics` of a run with that ``dt_save``:

* ``"fast"`` (the default for explicit FSAL Runge–Kutta solvers such as the default
  ``diffrax.Tsit5()``): a metrics-only loop over the chunk. It takes the solver's
  Butcher tableau, error estimate and dense interpolant from diffrax and calls the
  same ``drive.vector_field`` / ``drive.motion`` as :func:`~difffun.simulate`: no
  model equation is written here. Peaks along the steps (``peaks.py``): the loop
  carries each operand's running maximum at the step ends and the step where its
  interior extremum is estimated highest, which is evaluated exactly after the loop
  (all 13 metrics at 0.27x the stop-distance-only throughput instead of 0.07x, and
  at rtol 1e-10 at least 4.6x closer to 1 ms sampling than 10 ms sampling is; it
  compiles about twice as long). With ``dt_save``, per step it writes the
  interpolant at the sample times into a small per-point buffer; after the loop the
  samples are observed as ``simulate`` does and reduced in one pass. Asking only for
  stop distances skips both. Why it is faster than ``vmap(simulate)``: the state is
  a tuple of scalars, so XLA fuses each stage over the batch without the
  array-of-structs concatenations of a ``(batch, 4)`` state (4-6x per vector-field
  evaluation); the loop condition is "any point still running", so only the small
  state is selected per iteration, not diffrax's save buffers; the stages are
  unrolled instead of diffrax's inner stage loop; samples are observed once,
  vectorised, after the loop.
* ``"core"``: ``jax.vmap`` of :func:`~difffun.simulate` / :func:`~difffun.plan` with
  ``throw=False``; for other solvers (implicit ones such as ``diffrax.Kvaerno5()``),
  for ``friction_model = "stick_slip"`` (its phases are separate solves) and as the
  reference in tests. It always samples: every :data:`CORE_DT_SAVE` s when
  ``dt_save=None`` (``info["peaks"]`` says which).

Fixed steps (``SolverOptions(fixed_dt=...)``): constant steps, clipped to the law's
breakpoints, on a time grid shared by the chunk whenever no swept value moves the
breakpoints (law parameters and initial_speed are not swept). The law and its
trigonometry are then evaluated once per stage for the whole chunk, and no step-size
control runs: about 3x the adaptive throughput. :func:`fixed_step_deviation`
measures the accuracy cost on a few points first.

Chunk size. A power of two per device, at most 1024 points per CPU device and 65 536
per GPU (the fast engine; 256 / 4096 for the core one), capped so that a chunk stays
within half the free memory of a device. The per-point memory is first estimated
(fast engine: the state plus the sample buffer, ~(n_samples + 16) x 4 x 8 B, 77 kB
at dt_save = 0.01 s, plus the observation's temporaries; core: every sampled signal)
and then read from XLA's ``memory_analysis`` of the compiled chunk; a chunk over
budget is halved and recompiled. Larger chunks do not run faster on a CPU, and every
member of a chunk iterates until its slowest member is done, so a stiff point (short
wires) slows only its own chunk.

Failures. A point whose solve fails (diverges, exceeds ``max_steps``) has ``ok =
False``, NaN metrics and a status; a point that :func:`difffun.check_scenario` would
reject (slack wire at t = 0, a wire shorter than the travel) is run as a feasible
point and reported as ``"invalid:<reason>"`` with check_scenario's message. Neither
changes the other points' results. Every status names a :class:`difffun.RESULTS`
member: the solver's (both engines report them as ``simulate`` does) or the first
failing check of ``scenario_checks`` (in _engine/simulate.py), the very list that
check_scenario raises from.

Devices. On a CPU-only machine JAX shows one device; to shard over N cores set
``XLA_FLAGS=--xla_force_host_platform_device_count=N`` in the environment before
Python starts (``import difffun`` starts JAX). Multi-host: call
``jax.distributed.initialize()`` in every process first; the mesh then spans
``jax.devices()`` of all processes, every process builds the same points and feeds
only its own shards (``jax.make_array_from_callback``), its devices run only those
(either dispatch), and every process receives the whole table
(``multihost_utils.process_allgather`` of the sharded results)::

    import jax
    jax.distributed.initialize()  # coordinator address, process count and id: env
    import numpy as np
    import difffun as df
    base = df.load_scenario("scenario.toml")
    table = df.sweep(base, df.grid({"wire_length_1": np.linspace(39, 1283, 512),
                                    "passengers_1": np.linspace(0, 150, 64)}))
    if jax.process_index() == 0:
        table.to_csv("sweep.csv")
"""

from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import functools
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from .. import _objectives as objectives
from .._engine.drives import AbstractDrive
from .._engine.simulate import _n_samples, planner_algebraic, scenario_checks, simulate
from .._engine.solve import SolverOptions, step_controller
from .._errors import RESULTS, SCENARIO_CHECKS, DifffunInputError, did_you_mean
from .._io import write_rows
from .._progress import progress_bar
from .._objectives import METRIC_NAMES
from .._objectives import metrics as core_metrics
from .._plant import model
from .._plant.params import PARAM_UNITS, FunicularParams
from .._scenario import Scenario
from .peaks import StepPeaks, k_stack, signal_fields

__all__ = [
    "sweep",
    "grid",
    "Grid",
    "SweepTable",
    "fixed_step_deviation",
    "compare_tables",
    "sweep_names",
    "WORST_IS_MIN",
    "SAMPLES_PER_STEP",
    "CORE_DT_SAVE",
    "DISPATCHES",
]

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

#: How :func:`sweep` runs a chunk on several devices: ``"per_device"`` (the default;
#: every device runs the same single-device program, bit-identical across device
#: counts, one compile per device) or ``"spmd"`` (one ``shard_map`` program over the
#: mesh, one compile; agrees to ~1e-11 relative).
DISPATCHES: tuple[str, ...] = ("per_device", "spmd")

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
# Points: grids and lists of parameter sets


def sweep_names(base: Scenario) -> tuple[str, ...]:
    """The names a sweep over ``base`` accepts.

    Every :class:`~difffun.FunicularParams` field, ``initial_speed`` (m/s) and
    ``law.<field>`` for each scalar parameter of the base law (e.g. ``law.duration``
    for :class:`~difffun.Cycloidal`, ``law.deceleration`` for
    :class:`~difffun.ConstantDeceleration`).
    """
    return (*FunicularParams.field_names(), "initial_speed", *_law_fields(base.law))


def _law_fields(law) -> tuple[str, ...]:
    out = []
    for f in dataclasses.fields(law):
        value = getattr(law, f.name, None)
        if isinstance(value, jax.Array | np.ndarray) and np.ndim(value) == 0:
            out.append(f"law.{f.name}")
    return tuple(out)


def _unit(name: str) -> str:
    if name == "initial_speed":
        return "m/s"
    if name.startswith("law."):
        return "law units"
    return PARAM_UNITS.get(name, "-")


def _check_sweep_names(base: Scenario, names) -> None:
    known = sweep_names(base)
    for name in names:
        if name not in known:
            hint = did_you_mean(name, known)
            raise DifffunInputError(
                f"unknown sweep name {name!r}{hint} Sweepable: any parameter name, "
                f"initial_speed, or {', '.join(_law_fields(base.law)) or 'no law.*'}"
            )


def _as_values(name: str, values) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise DifffunInputError(
            f"{name}: sweep values must be numbers ({_unit(name)}); got {values!r}"
        ) from None
    if arr.ndim != 1 or arr.size == 0:
        raise DifffunInputError(f"{name}: give a non-empty 1-D sequence of values")
    if not np.all(np.isfinite(arr)):
        raise DifffunInputError(f"{name}: sweep values must be finite ({_unit(name)})")
    return arr


@dataclasses.dataclass(frozen=True)
class Grid:
    """The Cartesian product of 1-D axes (the first axis varies slowest).

    Attributes:
        axes: name -> 1-D values, in order.
    """

    axes: dict[str, np.ndarray]

    def __post_init__(self):
        if not self.axes:
            raise DifffunInputError("a sweep grid needs at least one axis")
        fixed = {k: _as_values(k, v) for k, v in self.axes.items()}
        object.__setattr__(self, "axes", fixed)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(v.size for v in self.axes.values())

    def points(self) -> dict[str, np.ndarray]:
        """The flattened points: name -> values, one entry per grid point."""
        mesh = np.meshgrid(*self.axes.values(), indexing="ij")
        return {k: m.ravel() for k, m in zip(self.axes, mesh, strict=True)}


def grid(axes: Mapping[str, Sequence[float]] | None = None, /, **more) -> Grid:
    """A :class:`Grid` from ``{name: values}`` and/or keyword axes.

    Example::

        grid({"law.duration": [8, 12, 16]}, passengers_1=np.linspace(0, 150, 16))
    """
    merged = dict(axes or {})
    merged.update(more)
    return Grid(merged)


def _points(
    points,
) -> tuple[dict[str, np.ndarray], tuple[int, ...] | None, dict | None]:
    """Normalise the ``points`` argument: (columns, grid shape or None, grid axes)."""
    if isinstance(points, Grid):
        return points.points(), points.shape, dict(points.axes)
    if isinstance(points, Mapping):
        cols = {k: _as_values(k, v) for k, v in points.items()}
        sizes = {v.size for v in cols.values()}
        if len(sizes) != 1:
            raise DifffunInputError(
                "a list of points needs equal-length columns (use difffun grid() for a "
                "Cartesian product); got lengths "
                + ", ".join(f"{k}={v.size}" for k, v in cols.items())
            )
        return cols, None, None
    if (
        isinstance(points, Sequence)
        and points
        and all(isinstance(p, Mapping) for p in points)
    ):
        names = list(points[0])
        for i, pt in enumerate(points):
            if list(pt) != names:
                raise DifffunInputError(
                    f"point {i} sets {sorted(pt)}; every point must set the same names "
                    f"{sorted(names)}"
                )
        return {k: _as_values(k, [pt[k] for pt in points]) for k in names}, None, None
    raise DifffunInputError(
        "points must be a difffun grid(...), a mapping name -> values, or a list of "
        "{name: value} dicts"
    )


# ------------------------------------------------------------------------------------
# The table


@dataclasses.dataclass
class SweepTable:
    """The result of :func:`sweep`: one row per point.

    Attributes:
        columns: name -> NumPy array, in order: the swept values (plus a derived
            ``wire_length_2``/``wire_length_1`` when the total length is kept), ``ok``
            (bool), the metrics (NaN where not ok), ``num_steps`` (accepted solver
            steps) and ``status`` (``"ok"``, a solver failure such as
            ``"max_steps_reached"``, or ``"invalid:<reason>"`` for an infeasible input).
        parameters: the parameter column names (swept and derived).
        metrics: the metric column names.
        shape: the grid's shape (None for a list of points); rows are in C order.
        axes: the grid's axes (None for a list of points).
        info: how it ran: engine, devices, chunk size, wall and compile time, sims/s,
            the messages of infeasible points.
    """

    columns: dict[str, np.ndarray]
    parameters: tuple[str, ...]
    metrics: tuple[str, ...]
    shape: tuple[int, ...] | None = None
    axes: dict[str, np.ndarray] | None = None
    info: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.columns["ok"].size)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def ok(self) -> np.ndarray:
        return self.columns["ok"]

    def as_grid(self, name: str) -> np.ndarray:
        """A column reshaped to the grid (``shape``)."""
        if self.shape is None:
            raise ValueError("as_grid needs a sweep over a grid, not a list of points")
        return np.asarray(self.columns[name]).reshape(self.shape)

    def worst(self) -> dict[str, dict]:
        """The worst ok point of each metric: ``{metric: {"value", "index", params}}``.

        Worst is the minimum for :data:`WORST_IS_MIN`, the maximum otherwise.
        """
        out = {}
        ok = self.columns["ok"]
        for name in self.metrics:
            vals = np.where(ok, self.columns[name], np.nan)
            if not np.any(np.isfinite(vals)):
                out[name] = None
                continue
            i = int(np.nanargmin(vals) if name in WORST_IS_MIN else np.nanargmax(vals))
            out[name] = {
                "value": float(vals[i]),
                "index": i,
                **{p: float(self.columns[p][i]) for p in self.parameters},
            }
        return out

    def to_csv(self, path) -> None:
        """Write one row per point (header: the column names; SI units), atomically."""
        names = list(self.columns)
        cols = [self.columns[n] for n in names]
        rows = ([_cell(v) for v in row] for row in zip(*cols, strict=True))
        write_rows(path, names, rows)


def _cell(v) -> str:
    if isinstance(v, str | np.str_):
        return str(v)
    if isinstance(v, bool | np.bool_):
        return "1" if v else "0"
    if isinstance(v, int | np.integer):
        return str(int(v))
    return f"{float(v):.12g}"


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


# ------------------------------------------------------------------------------------
# The fast engine: an explicit Runge–Kutta loop over the drive's vector field


def _tableau(solver):
    tab = solver.tableau
    a = [np.asarray(row, dtype=float) for row in tab.a_lower]
    b = np.asarray(tab.b_sol, dtype=float)
    e = None if tab.b_error is None else np.asarray(tab.b_error, dtype=float)
    c = np.asarray(tab.c, dtype=float)
    return a, b, e, c


def fast_engine_supports(solver) -> bool:
    """Whether the fast engine can run ``solver``: an explicit, FSAL Runge–Kutta
    method with an embedded error estimate (Tsit5, Dopri5, Dopri8, Bosh3, ...)."""
    if not isinstance(solver, diffrax.AbstractERK):
        return False
    tab = getattr(solver, "tableau", None)
    return (
        isinstance(tab, diffrax.ButcherTableau) and tab.fsal and tab.b_error is not None
    )


def _lincomb(coefs, vecs):
    """Σ c_j v_j over tuples of scalars (skipping zero coefficients)."""
    out = None
    for cj, vj in zip(coefs, vecs, strict=False):
        if cj == 0.0:
            continue
        term = tuple(float(cj) * x for x in vj)
        out = (
            term
            if out is None
            else tuple(o + x for o, x in zip(out, term, strict=True))
        )
    if out is None:
        out = tuple(jnp.zeros_like(x) for x in vecs[0])
    return out


def _axpy(y, h, d):
    return tuple(a + h * b for a, b in zip(y, d, strict=True))


class _Lane(eqx.Module):
    """One point's scenario inside the fast engine (recomputed where needed; cheap)."""

    p: FunicularParams
    v0: jax.Array
    drive: AbstractDrive
    st: model.Statics

    def field(self, t, y):
        d = self.drive.vector_field(t, jnp.stack(y), self.p, self.st, self.v0)
        return tuple(d[i] for i in range(len(y)))


def _lane(plan: _Plan, base: tuple, values: dict) -> _Lane:
    p, v0, law = _point(plan, base, values)
    return _Lane(p, v0, _drive(plan, p, v0, law), model.initial_statics(p, v0))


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


def _fast_chunk(plan: _Plan, base: tuple, values: dict):
    """Metrics of a chunk of points (the local shard): the fast engine.

    The loop runs over the whole chunk (its condition: any member still running), so
    only the small per-member state is selected each iteration. Each step integrates
    the drive's vector field with the solver's tableau and writes the dense
    interpolant at the sample times ``linspace(0, duration, n_samples)`` into a
    per-member buffer (``slots`` rows per step, one windowed scatter). After the loop
    the samples are observed exactly as :func:`~difffun.simulate` does
    (``drive.motion`` and the jerk along the flow) and reduced by
    :func:`difffun.metrics`. The sample times are shared by the chunk, so the law is
    evaluated once per sample for all members.
    """
    n_lanes = next(iter(values.values())).shape[0] if values else 1
    loop = _FastLoop(plan, base, n_lanes)
    S, y0 = jax.vmap(loop.lane_init, axis_name="lane")(values)
    T0 = {
        "t": jnp.asarray(0.0),
        "next_k": jnp.asarray(1, jnp.int32),
        "fresh": jnp.asarray(False),
        "steps": jnp.asarray(0, jnp.int32),
    }
    if not loop.shared:
        T0 = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n_lanes,)), T0)
    buf = (
        tuple(
            jnp.zeros((n_lanes, loop.n_s + loop.slots)).at[:, 0].set(a) for a in y0
        )
        if loop.slots
        else ()
    )
    t_axes = None if loop.shared else 0
    step = jax.vmap(
        loop.adaptive_step if loop.adaptive else loop.fixed_step,
        in_axes=(0, 0, t_axes),
        out_axes=(0, t_axes, 0, 0),
        axis_name="lane",
    )

    def cond(carry):
        S, T, _ = carry
        return jnp.any(loop.running(S, T))

    def body(carry):
        return loop.iterate(step, values, *carry)

    S, T, buf = jax.lax.while_loop(cond, body, (S, T0, buf))
    return jax.vmap(loop.lane_metrics, axis_name="lane")(values, S, buf)


class _FastLoop:
    """The pieces of the fast engine's loop over one chunk (used while tracing).

    Per member (under ``vmap`` over the chunk's points): :meth:`lane_init` (state,
    FSAL derivative, first step), :meth:`adaptive_step` / :meth:`fixed_step` (one
    step: :meth:`stages`, the error :meth:`_control`, the sample rows), and
    :meth:`lane_metrics` (observe the samples, reduce). Over the chunk:
    :meth:`running` and :meth:`iterate` (one iteration of the while loop).
    A member's failure is a :class:`~difffun.RESULTS` member (``S["status"]``).
    """

    def __init__(self, plan: _Plan, base: tuple, n_lanes: int):
        opts = plan.options
        self.plan, self.base, self.n_lanes = plan, base, n_lanes
        self.opts = opts
        self.solver = opts.solver
        self.duration = plan.duration
        self.n_s = plan.n_samples
        self.ts = jnp.linspace(0.0, plan.duration, plan.n_samples)
        self.slots = _slots(plan)
        self.shared = _shared_time(plan)
        self.adaptive = opts.fixed_dt is None
        self.a_tab, self.b_tab, self.e_tab, self.c_tab = _tableau(self.solver)
        if self.adaptive:  # diffrax's controller, as every solve's (an I-controller)
            self.controller = step_controller(opts)
            assert self.controller.pcoeff == 0 and self.controller.dcoeff == 0
            self.error_order = self.solver.error_order(
                diffrax.ODETerm(lambda t, y, args: y))
        self.fdt = None if self.adaptive else float(opts.fixed_dt)
        # Peaks along the steps (plan.along_steps): their state and refinement.
        self.peaks = StepPeaks(plan.metrics, self) if plan.along_steps else None

    # ---- the pieces of a step

    def ends_of(self, lane: _Lane):
        """The lane's breakpoints and the end of the run."""
        breaks = jnp.clip(lane.drive.breakpoints(lane.v0), 0.0, self.duration)
        return jnp.concatenate([breaks, jnp.asarray([self.duration])])

    def segment_end(self, ends, t):
        """The first breakpoint (or the end of the run) strictly after t."""
        return jnp.min(jnp.where(ends > t, ends, self.duration))

    def stages(self, lane, t, y, f_first, h, t_limit):
        """The Runge–Kutta stages of a step of size ``h`` and the new state."""
        ks = [f_first]
        for i, row in enumerate(self.a_tab):
            yi = _axpy(y, h, _lincomb(row, ks))
            ti = jnp.minimum(t + self.c_tab[i] * h, t_limit)
            ks.append(lane.field(ti, yi))
        return ks, _axpy(y, h, _lincomb(self.b_tab, ks))

    def fresh_f(self, lane, fresh, t, y, S):
        """The FSAL derivative and (peaks along the steps) the signals at the step's
        start, evaluated again after a breakpoint (the right limit), only on
        iterations where some member of the chunk needs it."""
        need = jax.lax.pmax(fresh.astype(jnp.int32), "lane") > 0
        kept = (S["f"], S.get("signals"))

        def again():
            f = tuple(
                jnp.where(fresh, a, b)
                for a, b in zip(lane.field(t, y), S["f"], strict=True)
            )
            if self.peaks is None:
                return f, None
            return f, self.peaks.fresh(lane, fresh, t, y, f, S)

        return jax.lax.cond(need, again, lambda: kept)

    def advance_peaks(self, lane, S, sig0, times, step, accept) -> dict:
        """The peaks' state entries after a step (none without peaks along steps)."""
        if self.peaks is None:
            return {}
        return self.peaks.advance(lane, S, sig0, *times, *step, accept)

    def sample_rows(self, t0, t1, h, y, y1, ks, next_k):
        """The dense interpolant at ts[next_k], ..., ts[next_k + slots - 1] and how
        many of those lie in (t0, t1]."""
        n_s = self.n_s
        interp = self.solver.interpolation_cls(
            t0=t0, t1=t1, y0=y, y1=y1, k=k_stack(h, ks))
        idx = next_k + jnp.arange(self.slots)
        tk = self.ts[jnp.minimum(idx, n_s - 1)]
        rows = jax.vmap(interp.evaluate)(tk)
        count = jnp.sum(((idx < n_s) & (tk <= t1)).astype(jnp.int32))
        return rows, count

    # ---- initial state, per member

    def lane_init(self, v):
        """(state dict, initial state) of one member."""
        lane = _lane(self.plan, self.base, v)
        y0 = tuple(lane.drive.initial_state(lane.p, lane.st, lane.v0))
        f0 = lane.field(jnp.asarray(0.0), y0)
        S = {
            "y": y0,
            "f": f0,
            "accepted": jnp.asarray(0, jnp.int32),
            "status": RESULTS.successful,
        }
        if self.peaks is not None:
            S.update(self.peaks.initial(lane, y0, f0))
        if self.adaptive:
            S["dt"] = (
                self._first_step(lane, y0)
                if self.opts.dt0 is None
                else jnp.asarray(self.opts.dt0, float)
            )
        return S, y0

    def _first_step(self, lane, y0):
        """Initial step: the controller's own choice (Hairer, Nørsett & Wanner)."""
        term = diffrax.ODETerm(lambda t, y, args: lane.field(t, y))
        t1, _ = self.controller.init(
            term, 0.0, self.duration, y0, None, None,
            lambda term, t, y, args: term.vf(t, y, args), self.error_order)
        return jnp.asarray(t1, float)

    # ---- one step, per member

    def _control(self, t, h, dt, clipped, y, y1, ks):
        """The controller's verdict on a step: (accepted, finite, next step size).

        diffrax's ``PIDController.adapt_step_size`` on the step's embedded error. An
        I-controller keeps no memory between steps, so its initial state is passed
        each time (asserted in ``__init__``). Two rules of this loop on top: a step
        with non-finite values shrinks by 0.2, and a step shortened to land on a
        breakpoint or a sample does not shrink the next one.
        """
        y_error = tuple(h * e for e in _lincomb(self.e_tab, ks))
        state = (jnp.asarray(1.0), jnp.asarray(1.0), False)
        keep, t0n, t1n, _, _, _ = self.controller.adapt_step_size(
            t, t + h, y, y1, None, y_error, self.error_order, state)
        finite = jnp.all(jnp.isfinite(jnp.stack([*y1, *y_error])))
        accept = finite & keep
        dt_next = jnp.where(finite, t1n - t0n, 0.2 * h)
        dt_next = jnp.where(accept & clipped, jnp.maximum(dt_next, dt), dt_next)
        return accept, finite, dt_next

    def adaptive_step(self, v, S, T):
        """One adaptive step of one member: (S, T, sample rows, accepted)."""
        lane = _lane(self.plan, self.base, v)
        n_s, ts, slots, duration = self.n_s, self.ts, self.slots, self.duration
        t, y, dt, next_k = T["t"], S["y"], S["dt"], T["next_k"]
        f_first, sig0 = self.fresh_f(lane, T["fresh"], t, y, S)
        seg = self.segment_end(self.ends_of(lane), t)
        lim = seg
        if slots:  # at most `slots` samples per step
            last = next_k + slots - 1
            lim = jnp.where(
                last < n_s, jnp.minimum(seg, ts[jnp.minimum(last, n_s - 1)]), seg
            )
        clipped = dt >= lim - t
        h = jnp.where(clipped, lim - t, dt)
        t1 = jnp.where(clipped, lim, t + h)
        ks, y1 = self.stages(lane, t, y, f_first, h, jnp.nextafter(seg, -jnp.inf))
        accept, finite, dt_next = self._control(t, h, dt, clipped, y, y1, ks)
        steps = T["steps"] + 1
        status = RESULTS.where(
            ~accept & (t + dt_next <= t),
            RESULTS.where(finite, RESULTS.dt_min_reached, RESULTS.nonfinite),
            RESULTS.successful,
        )
        status = RESULTS.where(
            (status == RESULTS.successful)
            & (steps >= self.opts.max_steps)
            & ~(accept & (t1 >= duration)),
            RESULTS.max_steps_reached,
            status,
        )
        rows, count = (
            self.sample_rows(t, t1, h, y, y1, ks, next_k) if slots else ((), 0)
        )
        S_new = {
            "y": tuple(jnp.where(accept, a, b) for a, b in zip(y1, y, strict=True)),
            "f": tuple(
                jnp.where(accept, a, b) for a, b in zip(ks[-1], f_first, strict=True)
            ),
            "dt": dt_next,
            "accepted": S["accepted"] + accept.astype(jnp.int32),
            "status": status,
            **self.advance_peaks(lane, S, sig0, (t, t1, seg), (y, y1, ks), accept),
        }
        T_new = {
            "t": jnp.where(accept, t1, t),
            "next_k": (next_k + jnp.where(accept, count, 0)).astype(jnp.int32),
            "fresh": accept & clipped & (t1 == seg) & (seg < duration),
            "steps": steps,
        }
        return S_new, T_new, rows, accept

    def fixed_step(self, v, S, T):
        """One constant step of one member: (S, T, sample rows, True)."""
        lane = _lane(self.plan, self.base, v)
        fdt, duration = self.fdt, self.duration
        t, y, next_k = T["t"], S["y"], T["next_k"]
        f_first, sig0 = self.fresh_f(lane, T["fresh"], t, y, S)
        seg = self.segment_end(self.ends_of(lane), t)
        # Land on a breakpoint instead of leaving a sliver shorter than 1e-9 dt.
        clipped = fdt * (1 + 1e-9) >= seg - t
        h = jnp.where(clipped, seg - t, fdt)
        t1 = jnp.where(clipped, seg, t + h)
        ks, y1 = self.stages(lane, t, y, f_first, h, jnp.nextafter(seg, -jnp.inf))
        finite = jnp.all(jnp.stack([jnp.isfinite(a) for a in y1]))
        ok = S["status"] == RESULTS.successful
        steps = T["steps"] + 1
        status = RESULTS.where(ok & ~finite, RESULTS.nonfinite, S["status"])
        status = RESULTS.where(
            (status == RESULTS.successful)
            & (steps >= self.opts.max_steps)
            & (t1 < duration),
            RESULTS.max_steps_reached,
            status,
        )
        rows, count = (
            self.sample_rows(t, t1, h, y, y1, ks, next_k) if self.slots else ((), 0)
        )
        S_new = {
            "y": y1,
            "f": tuple(ks[-1]),
            "status": status,
            "accepted": S["accepted"]
            + (status == RESULTS.successful).astype(jnp.int32),
            **self.advance_peaks(
                lane, S, sig0, (t, t1, seg), (y, y1, ks), jnp.asarray(True)),
        }
        T_new = {
            "t": t1,
            "next_k": (next_k + count).astype(jnp.int32),
            "fresh": clipped & (seg < duration),
            "steps": steps,
        }
        return S_new, T_new, rows, jnp.asarray(True)

    # ---- the loop over the chunk

    def running(self, S, T):
        """Which members still step."""
        t = T["t"]
        if self.adaptive:
            return (t < self.duration) & (S["status"] == RESULTS.successful)
        return (t < self.duration) & (T["steps"] < self.opts.max_steps)

    def iterate(self, step, values, S, T, buf):
        """One iteration of the while loop: step every member, write its samples,
        keep the new state of the members still running."""
        active = self.running(S, T)
        if self.shared:
            active = jnp.broadcast_to(active, (self.n_lanes,))
        S_new, T_new, rows, _ = step(values, S, T)
        if self.slots:
            buf = self._write_rows(buf, rows, active, T["next_k"])

        def keep(new, old):
            return jnp.where(
                active.reshape(active.shape + (1,) * (new.ndim - 1)), new, old
            )

        S = jax.tree_util.tree_map(keep, S_new, S)
        T = T_new if self.shared else jax.tree_util.tree_map(keep, T_new, T)
        return S, T, buf

    def _write_rows(self, buf, rows, active, next_k):
        """Write a step's sample rows into the per-member buffers."""
        if self.shared:
            # One window for everybody: a plain in-place dynamic-update-slice.
            return tuple(
                jax.lax.dynamic_update_slice(b, r, (jnp.int32(0), next_k))
                for b, r in zip(buf, rows, strict=True)
            )
        # Finished members write into the spare rows past the samples.
        start = jnp.where(active, next_k, self.n_s)
        return tuple(
            jax.vmap(lambda bi, ri, si: jax.lax.dynamic_update_slice(bi, ri, (si,)))(
                b, r, start
            )
            for b, r in zip(buf, rows, strict=True)
        )

    # ---- metrics, per member

    def lane_metrics(self, v, S, buf):
        """The metrics, ``status`` code and ``num_steps`` of one member."""
        lane = _lane(self.plan, self.base, v)
        ok = S["status"] == RESULTS.successful
        if self.slots:
            ys = tuple(b[: self.n_s] for b in buf)
            sampled = _observe(lane.drive, lane.p, lane.st, lane.v0, self.ts, ys)
            maxima = _sample_maxima(sampled, self.plan.metrics)
        else:  # peaks along the steps or stop distances only: the final state
            sampled = self._final_state(lane, S["y"])
            maxima = {} if self.peaks is None else self.peaks.refine(lane, S)
        ms = objectives.finish_metrics(
            maxima,
            sampled,
            self.plan.metrics,
            (sampled.car1_final_speed, sampled.car2_final_speed),
        )
        out = {k: jnp.where(ok, ms[k], jnp.nan) for k in self.plan.metrics}
        out["status"] = _status_code(S["status"])
        out["num_steps"] = S["accepted"]
        return out

    def _final_state(self, lane, y) -> _Sampled:
        """The signals of the stop metrics from the state at the end of the run."""
        duration = self.duration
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


# ------------------------------------------------------------------------------------
# Compilation, chunking and sharding

_TRACES = {"count": 0}  # how often a chunk function was traced (tests: no retrace)
_COMPILED: collections.OrderedDict = collections.OrderedDict()  # LRU of executables
_COMPILED_MAX = 128  # (plan, device or mesh, lanes) entries


def _local_chunk(plan: _Plan):
    """One device's share of a chunk, as a traceable function of (base, values)."""

    def local(base, values):
        _TRACES["count"] += 1
        if plan.engine == "fast":
            return _fast_chunk(plan, base, values)
        return jax.vmap(lambda v: _core_point(plan, base, v))(values)

    return local


@functools.lru_cache(maxsize=64)
def _chunk_function(plan: _Plan):
    """The jitted single-device chunk function (``dispatch="per_device"``).

    There is deliberately no ``shard_map`` here: every device runs this very program,
    compiled for one device (:func:`_compiled`), so that a point's result does not
    depend on how many devices share the chunk. An SPMD program over an N-device mesh
    (:func:`_spmd_chunk_function`) is compiled through XLA's SPMD partitioner
    pipeline, whose clean-up passes (CSE, DCE) run before the algebraic simplifier;
    the simplifier's value-changing rewrites (re-association of products and
    quotients) then land elsewhere than in the single-device compile, and results
    differ in the last bits (1e-11 relative in peak accelerations, which are
    differences of large tensions).
    """
    return jax.jit(_local_chunk(plan))


@functools.lru_cache(maxsize=16)
def _spmd_chunk_function(plan: _Plan, mesh: Mesh):
    """The jitted SPMD chunk function over a 1-D mesh (``dispatch="spmd"``).

    ``jax.shard_map`` of the same per-device body, the points split over the mesh
    axis ``"points"`` and the base replicated: one program, compiled once by XLA's
    SPMD partitioner for every device of every process. Its results agree with the
    single-device program's to ~1e-11 relative, not bit for bit (see
    :func:`_chunk_function`).
    """
    sharded = jax.shard_map(
        _local_chunk(plan),
        mesh=mesh,
        in_specs=(P(), P("points")),
        out_specs=P("points"),
        check_vma=False,
    )
    return jax.jit(sharded)


@functools.lru_cache(maxsize=64)
def _problem_function(plan: _Plan):
    return jax.jit(
        jax.vmap(lambda base, v: _scenario_status(plan, base, v), in_axes=(None, 0))
    )


def _memory_budget(devices) -> int:
    """Bytes one chunk may use on one device: half of what is free."""
    dev = devices[0]
    try:
        stats = dev.memory_stats()
    except Exception:  # noqa: BLE001 - CPU devices may not implement it
        stats = None
    if stats and "bytes_limit" in stats:
        free = stats["bytes_limit"] - stats.get("bytes_in_use", 0)
        return max(int(0.5 * free), 1 << 26)
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except OSError:
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = 4 << 30
    # CPU devices share the host memory.
    return max(int(0.5 * avail / max(len(devices), 1)), 1 << 26)


def _estimate_point_bytes(plan: _Plan, n_state: int) -> int:
    """A-priori memory per point (bytes) before the compiled figure is known."""
    small = 8 * n_state * 24 + 4096  # state, FSAL derivative, stages, scalars
    if plan.engine == "fast":
        if plan.along_steps or not _needs_samples(plan.metrics):
            return small
        # the sample buffer, and ~16 observed signals over the samples afterwards
        rows = plan.n_samples + _slots(plan)
        return small + 8 * rows * n_state + 8 * plan.n_samples * 16
    # core: simulate() keeps every sample of every signal (and diffrax its buffers).
    return small + 8 * plan.n_samples * (3 * n_state + 3 * 16)


def _lanes_per_device(n_points: int, n_dev: int, target: int, cap: int) -> int:
    per = max(1, math.ceil(n_points / n_dev))
    lanes = 1 << max(0, math.ceil(math.log2(per)))  # powers of two: reuse compiles
    return max(1, min(lanes, target, cap))


def _default_target(platform: str, plan: _Plan) -> int:
    if platform == "cpu":
        return 1024 if plan.engine == "fast" else 256
    return 1 << 16 if plan.engine == "fast" else 4096


def _to_mesh(arrays: dict[str, np.ndarray], sharding: NamedSharding) -> dict:
    """Put a chunk on the mesh: global arrays with the point axis split across the
    devices (on several processes each process supplies only its own shards)."""
    if jax.process_count() == 1:
        return {k: jax.device_put(v, sharding) for k, v in arrays.items()}
    return {
        k: jax.make_array_from_callback(v.shape, sharding, lambda idx, v=v: v[idx])
        for k, v in arrays.items()
    }


def _assemble(outs: list[dict], sharding: NamedSharding) -> dict:
    """This process's per-device results (``dispatch="per_device"``) as global arrays
    sharded like the chunk (``jax.make_array_from_single_device_arrays``: no copy)."""
    n = sharding.mesh.devices.size * int(outs[0]["status"].shape[0])
    return {
        k: jax.make_array_from_single_device_arrays(
            (n,), sharding, [o[k] for o in outs]
        )
        for k in outs[0]
    }


def _from_mesh(tree) -> dict:
    """One chunk's result (global arrays on the mesh) as NumPy, on every process."""
    if jax.process_count() == 1:
        return jax.tree_util.tree_map(np.asarray, tree)
    from jax.experimental import multihost_utils

    return jax.tree_util.tree_map(
        np.asarray, multihost_utils.process_allgather(tree, tiled=True)
    )


class _Progress:
    """The sweep's progress (difffun's one bar, tqdm) over the points, chunk by chunk."""

    def __init__(self, total: int, points: int, show: bool | None):
        self.total = total
        self.bar = progress_bar(points, "sweep", "sim", show)

    def __call__(self, done: int, points_done: int):
        self.bar.update(points_done - self.bar.n)
        self.bar.set_postfix_str(f"chunk {done}/{self.total}", refresh=False)
        if done >= self.total:
            self.bar.close()


# ------------------------------------------------------------------------------------
# The public entry point


def sweep(
    base: Scenario,
    points,
    *,
    metrics: Sequence[str] | None = None,
    dt_save: float | None = None,
    options: SolverOptions | None = None,
    keep_total_length: bool | None = None,
    engine: str = "auto",
    chunk_size: int | None = None,
    devices: Sequence | None = None,
    dispatch: str = "per_device",
    samples_per_step: int = SAMPLES_PER_STEP,
    progress: bool | None | Callable[[int, int], None] = False,
) -> SweepTable:
    """Run ``base`` at every point and tabulate the metrics.

    Args:
        base: the scenario every point starts from (its law, target, duration, solver
            options).
        points: a :func:`grid` (Cartesian product), a mapping ``name -> values`` of
            equal lengths (a list of points), or a list of ``{name: value}`` dicts.
            Names: any :class:`~difffun.FunicularParams` field, ``initial_speed``
            (m/s) and ``law.<field>`` (:func:`sweep_names`).
        metrics: metric names (default: all of :data:`difffun.METRIC_NAMES`).
            Asking only for stop distances skips the peaks altogether.
        dt_save: ``None`` (default): the fast engine takes the peaks along its steps,
            the supremum of each signal over the run (its exact value at the step
            ends and, in the step where it is estimated highest, at a refined
            interior point; never above the numerical solution's true peak); the
            core engine samples every :data:`CORE_DT_SAVE` s. A number: peaks over
            samples every ``dt_save`` s, exactly as :func:`difffun.metrics` of a run
            with that ``dt_save`` (both engines). ``info["peaks"]`` is ``"steps"`` or
            ``"samples"``.
        options: solver options (default: the scenario's). ``fixed_dt`` selects
            constant steps (see :func:`fixed_step_deviation`).
        keep_total_length: keep wire_length_1 + wire_length_2 at the base's total, so
            that sweeping one wire length moves the stop position along the track: the
            other length becomes a derived column. ``None`` (default) turns it on when
            exactly one of the two wire lengths is swept.
        engine: ``"fast"`` (explicit Runge–Kutta solvers), ``"core"``
            (vmapped :func:`~difffun.simulate`), or ``"auto"`` (fast when the solver
            allows it).
        chunk_size: points per compiled call (rounded up to a multiple of the device
            count). Default: a power of two per device, at most 1024 per CPU device
            (65 536 per GPU) for the fast engine, within half the free memory by the
            compiled per-point estimate (``memory_analysis``).
        devices: the devices of the 1-D mesh each chunk is split over (default:
            ``jax.devices()``, every device of every process).
        dispatch: how the devices run their shards (:data:`DISPATCHES`).
            ``"per_device"`` (default): every device runs the same single-device
            program on its shard; results are bit-identical whatever the number of
            devices (for the same points per device); one compile per device.
            ``"spmd"``: one SPMD program (``jax.shard_map`` over the mesh, compiled
            once by XLA's SPMD partitioner for all devices); results agree with a
            one-device sweep to ~1e-11 relative, not bit for bit.
        samples_per_step: sample slots per adaptive step with ``dt_save``
            (:data:`SAMPLES_PER_STEP`).
        progress: a progress bar on stderr (tqdm): ``True`` always, ``None`` when
            stderr is a terminal, ``False`` never; or ``f(chunks_done, points_done)``.

    Returns:
        A :class:`SweepTable`. A point whose solve fails (diverges, runs out of steps)
        has ``ok=False``, NaN metrics and a ``status``; so does an infeasible point
        (slack wire at t = 0, a wire shorter than the travel), with
        ``status="invalid:<reason>"`` and the full message in ``info["invalid"]``.
        Neither affects the other points.

    Raises:
        DifffunInputError: unknown names, non-finite values, a parameter value that is
            invalid on its own (negative mass, ...), inconsistent point lists.
    """
    t_start = time.perf_counter()
    _check_sweep_args(base, dispatch)
    cols, shape, axes = _points(points)
    _check_sweep_names(base, cols)
    swept = list(cols)
    derived = _keep_total_length(base, cols, keep_total_length)
    metric_names = _check_metrics(metrics)
    options = base.options if options is None else options
    plan = _make_plan(
        base, cols, metric_names, dt_save, options, engine, samples_per_step
    )
    base_tree = (base.params, jnp.asarray(base.initial_speed, dtype=float), base.law)
    values = {
        k: np.asarray(v, dtype=float)
        for k, v in cols.items()
        if k in (*plan.param_names, *plan.law_names, "initial_speed")
    }

    # Per-point feasibility: infeasible points run as a feasible one (so that they
    # cannot fail the batch) and are reported afterwards.
    codes, invalid_info = _feasibility(plan, base_tree, values)
    invalid = codes >= _FIRST_CHECK
    if np.any(invalid):
        good = int(np.flatnonzero(~invalid)[0])
        values = {k: np.where(invalid, v[good], v) for k, v in values.items()}

    out, run = _execute(
        plan, base, base_tree, values, devices, chunk_size, progress, dispatch
    )
    columns = _table_columns(
        {k: cols[k] for k in (*swept, *derived)}, metric_names, out, codes, invalid
    )
    info = _table_info(plan, options, columns, invalid, invalid_info, run, t_start)
    info["keep_total_length"] = bool(derived)
    ok = columns["ok"]
    info["mean_steps"] = (
        float(np.mean(columns["num_steps"][ok])) if ok.any() else None
    )
    return SweepTable(
        columns=columns,
        parameters=(*swept, *derived),
        metrics=metric_names,
        shape=shape,
        axes=axes,
        info=info,
    )


def _check_sweep_args(base, dispatch) -> None:
    if not isinstance(base, Scenario):
        raise DifffunInputError(
            f"base must be a difffun.Scenario; got {type(base).__name__}"
        )
    if dispatch not in DISPATCHES:
        raise DifffunInputError(
            f"dispatch must be one of {', '.join(map(repr, DISPATCHES))}; got "
            f"{dispatch!r}"
        )


def _table_columns(params: dict, metric_names, out: dict, codes, invalid) -> dict:
    """The table's columns: the point's values, ok, the metrics, num_steps, status."""
    status = np.where(invalid, codes, out["status"].astype(int))
    ok = status == 0
    columns: dict[str, np.ndarray] = {
        k: np.asarray(v, dtype=float) for k, v in params.items()
    }
    columns["ok"] = ok
    for m in metric_names:
        columns[m] = np.where(ok, out[m], np.nan)
    columns["num_steps"] = np.where(invalid, 0, out["num_steps"]).astype(int)
    columns["status"] = np.array([_status_name(int(c)) for c in status], dtype=object)
    return columns


def _table_info(plan, options, columns, invalid, invalid_info, run, t_start) -> dict:
    """``SweepTable.info`` (less keep_total_length and mean_steps)."""
    ok = columns["ok"]
    n_points = int(ok.size)
    return {
        "engine": plan.engine,
        "points": n_points,
        "ok": int(ok.sum()),
        "failed": int((~ok & ~invalid).sum()),
        "invalid": invalid_info,
        **run,
        "wall_s": time.perf_counter() - t_start,
        "sims_per_s": n_points / run["run_s"] if run["run_s"] > 0 else float("inf"),
        "peaks": "steps" if plan.along_steps else "samples",
        "dt_save": None if plan.along_steps else plan.duration / (plan.n_samples - 1),
        "n_samples": None if plan.along_steps else plan.n_samples,
        "rtol": options.rtol,
        "atol": options.atol,
        "fixed_dt": options.fixed_dt,
        "solver": type(options.solver).__name__,
    }


def _keep_total_length(base: Scenario, cols: dict, keep: bool | None) -> list[str]:
    """Add the other wire length (total − swept) to ``cols``; return the added name."""
    swept = [n for n in _LENGTHS if n in cols]
    if keep is None:
        keep = len(swept) == 1
    if not keep:
        return []
    if len(swept) != 1:
        raise DifffunInputError(
            "keep_total_length needs exactly one of wire_length_1, wire_length_2 in "
            f"the sweep; got {' and '.join(swept) or 'neither'}"
        )
    name = swept[0]
    other = _LENGTHS[1 - _LENGTHS.index(name)]
    total = float(base.params.wire_length_1) + float(base.params.wire_length_2)
    rest = total - cols[name]
    if np.any(rest <= 0):
        raise DifffunInputError(
            f"{name} up to {cols[name].max():g} m leaves {other} = total - {name} "
            f"<= 0 m (total {total:g} m); keep {name} below {total:g} m or turn "
            "keep_total_length off"
        )
    cols[other] = rest
    return [other]


def _check_metrics(metrics) -> tuple[str, ...]:
    names = tuple(METRIC_NAMES if metrics is None else metrics)
    if not names:
        raise DifffunInputError("give at least one metric")
    for m in names:
        if m not in METRIC_NAMES:
            hint = did_you_mean(m, METRIC_NAMES)
            raise DifffunInputError(
                f"unknown metric {m!r}{hint} Known: {', '.join(METRIC_NAMES)}"
            )
    return names


def _make_plan(base, cols, metric_names, dt_save, options, engine, samples_per_step):
    along = dt_save is None
    try:
        dt_save = CORE_DT_SAVE if along else float(dt_save)
    except (TypeError, ValueError):
        raise DifffunInputError(
            f"dt_save must be a number of seconds or None; got {dt_save!r}"
        ) from None
    if not (0 < dt_save <= base.duration):
        raise DifffunInputError(f"dt_save must be in (0, duration] s; got {dt_save}")
    if not isinstance(options, SolverOptions):
        raise DifffunInputError("options must be a difffun.SolverOptions")
    if engine not in ("auto", "fast", "core"):
        raise DifffunInputError(
            f"engine must be 'auto', 'fast' or 'core'; got {engine!r}"
        )
    stick_slip = base.params.friction_model == "stick_slip"
    if engine == "auto":
        fast = fast_engine_supports(options.solver) and not stick_slip
        engine = "fast" if fast else "core"
    elif engine == "fast" and stick_slip:
        raise DifffunInputError(
            "engine='fast' integrates one smooth vector field; friction_model = "
            "'stick_slip' runs on engine='core' (vmap of simulate/plan, phase by "
            "phase), which engine='auto' chooses"
        )
    elif engine == "fast" and not fast_engine_supports(options.solver):
        raise DifffunInputError(
            "the fast engine needs an explicit FSAL Runge-Kutta solver with an error "
            f"estimate (Tsit5, Dopri5, ...); got {type(options.solver).__name__}: use "
            "engine='core'"
        )
    if int(samples_per_step) < 1:
        raise DifffunInputError("samples_per_step must be >= 1")
    param_names = tuple(n for n in cols if n in FunicularParams.field_names())
    # Per-field checks, eagerly and for every point at once (the values are concrete):
    # a value that is invalid on its own is an input error, not an infeasible point.
    base.params.replace(**{n: jnp.asarray(cols[n]) for n in param_names}).validate()
    # The planner's algebraic form, chosen as plan() does: wire_damping concretely 0.
    sigma = cols.get("wire_damping", np.asarray(float(base.params.wire_damping)))
    return _Plan(
        engine=engine,
        on=base.on,
        algebraic=base.on != "capstan" and planner_algebraic(sigma),
        duration=float(base.duration),
        n_samples=_n_samples(float(base.duration), dt_save),
        options=options,
        metrics=metric_names,
        param_names=param_names,
        law_names=tuple(n for n in cols if n.startswith("law.")),
        speed="initial_speed" in cols,
        samples_per_step=int(samples_per_step),
        along_steps=along and engine == "fast" and _needs_samples(metric_names),
    )


def _feasibility(plan, base_tree, values):
    """Per-point status codes of the scenario checks, and for each failing check
    found: its count, first point and message (check_scenario's, from RESULTS)."""
    fn = _problem_function(plan)
    codes = np.asarray(fn(base_tree, {k: jnp.asarray(v) for k, v in values.items()}))
    info = {}
    for code in np.unique(codes[codes >= _FIRST_CHECK]):
        name = _STATUS_NAMES[int(code)]
        info[name] = {
            "count": int(np.sum(codes == code)),
            "first_index": int(np.flatnonzero(codes == code)[0]),
            "message": RESULTS[getattr(RESULTS, name)],
        }
    if codes.size and np.all(codes >= _FIRST_CHECK):
        first = next(iter(info.values()))
        raise DifffunInputError(
            "every point of the sweep is infeasible; e.g. point "
            f"{first['first_index']}: {first['message']}"
        )
    return codes, info


def _execute(plan, base, base_tree, values, devices, chunk_size, progress, dispatch):
    """Run every point: chunks split over a 1-D mesh of the devices.

    Each chunk goes on the mesh as ``NamedSharding(mesh, P("points"))`` arrays. With
    ``dispatch="per_device"`` every device runs the same single-device program on its
    shard (see :func:`_chunk_function`) and the shards of the results are assembled
    into arrays with that same sharding; with ``"spmd"`` one SPMD program
    (``shard_map``, :func:`_spmd_chunk_function`) runs on the whole mesh.
    """
    n_points = next(iter(values.values())).size if values else 1
    devices = list(jax.devices() if devices is None else devices)
    n_dev = len(devices)
    mesh = Mesh(np.array(devices), ("points",))
    # This process's devices and their positions in the mesh (all of them on one
    # process): device `pos` holds rows pos * lanes ... (pos + 1) * lanes of a chunk.
    mine = [
        (i, d) for i, d in enumerate(devices) if d.process_index == jax.process_index()
    ]
    if not mine:
        raise DifffunInputError("none of the sweep's devices belongs to this process")
    budget = _memory_budget(devices)
    lanes = _initial_lanes(plan, base, base_tree, devices, n_points, chunk_size, budget)
    runner = _Runner(plan, mesh, mine, dispatch)
    compile_s, per_point, lanes = runner.compile(
        base_tree, values, lanes, budget, adjustable=chunk_size is None
    )
    chunk = lanes * n_dev
    n_chunks = math.ceil(n_points / chunk)
    padded = n_chunks * chunk
    pad = {
        k: np.concatenate([v, np.full(padded - n_points, v[0])])
        for k, v in values.items()
    }
    if callable(progress):
        report = progress
    else:
        report = _Progress(n_chunks, n_points, progress) if progress is not False else None
    t_run = time.perf_counter()
    outs, shards = _run_chunks(runner, pad, n_chunks, chunk, n_points, report)
    run_s = time.perf_counter() - t_run
    merged = {k: np.concatenate([o[k] for o in outs])[:n_points] for k in outs[0]}
    run = {
        "dispatch": dispatch,
        "executables": runner.n_exe,
        "devices": [str(d) for d in devices],
        "device_kind": devices[0].device_kind,
        "platform": devices[0].platform,
        "process_count": jax.process_count(),
        "chunk_size": chunk,
        "chunks": n_chunks,
        "padded_points": padded - n_points,
        "points_per_device": shards,
        "bytes_per_point": per_point,
        "memory_budget_bytes": budget,
        "compile_s": compile_s,
        "run_s": run_s,
    }
    return merged, run


def _initial_lanes(plan, base, base_tree, devices, n_points, chunk_size, budget):
    """Points per device of a chunk before compiling: ``chunk_size`` split over the
    devices, or the default target within the a-priori memory estimate."""
    n_dev = len(devices)
    if chunk_size is not None:
        if int(chunk_size) < 1:
            raise DifffunInputError("chunk_size must be >= 1")
        return math.ceil(int(chunk_size) / n_dev)
    v0 = base_tree[1]
    n_state = int(
        base.drive(plan.algebraic)
        .initial_state(base.params, model.initial_statics(base.params, v0), v0)
        .shape[0]
    )
    cap = max(1, budget // _estimate_point_bytes(plan, n_state))
    target = _default_target(devices[0].platform, plan)
    return _lanes_per_device(n_points, n_dev, target, cap)


class _Runner:
    """A sweep's compiled chunk function(s) and how to launch one chunk on the mesh."""

    def __init__(self, plan, mesh, mine, dispatch):
        self.plan, self.mesh, self.mine, self.dispatch = plan, mesh, mine, dispatch
        self.sharding = NamedSharding(mesh, P("points"))

    def compile(self, base_tree, values, lanes, budget, *, adjustable):
        """Compile (or fetch) for ``lanes`` points per device; put the base on the
        devices. Returns (compile seconds, bytes per point, lanes)."""
        if self.dispatch == "spmd":
            self.compiled, compile_s, per_point, lanes = _compiled_spmd(
                self.plan, self.mesh, base_tree, values, lanes, budget,
                adjustable=adjustable,
            )
            self.n_exe = 1
            self.base_dev = jax.device_put(base_tree, NamedSharding(self.mesh, P()))
        else:
            self.executables, compile_s, per_point, lanes = _compiled(
                self.plan,
                [d for _, d in self.mine],
                base_tree,
                values,
                lanes,
                budget,
                adjustable=adjustable,
            )
            self.n_exe = len(self.executables)
            self.base_on = [jax.device_put(base_tree, d) for _, d in self.mine]
        return compile_s, per_point, lanes

    def launch(self, piece: dict):
        """One chunk (NumPy columns) on the mesh, computed asynchronously; the result
        is a dict of global arrays sharded like the chunk."""
        piece = _to_mesh(piece, self.sharding)
        if self.dispatch == "spmd":
            return self.compiled(self.base_dev, piece)
        # Every device's shard through the same single-device program (one compile
        # per device of one HLO module), on `lanes` points each.
        local = {
            k: {s.device: s.data for s in a.addressable_shards}
            for k, a in piece.items()
        }
        res = [
            exe(b, {k: local[k][d] for k in piece})
            for (_, d), exe, b in zip(
                self.mine, self.executables, self.base_on, strict=True
            )
        ]
        return _assemble(res, self.sharding)


def _run_chunks(runner: _Runner, pad: dict, n_chunks, chunk, n_points, report):
    """Launch every chunk, keeping one queued while the previous one finishes.

    Returns the chunks' results as NumPy (in order) and where each device's share
    lived (device name -> points).
    """
    outs: list = []
    shards: dict = {}
    pending: list = []

    def collect(out):
        if not shards:
            # Where each share lives: the devices that hold the result's shards.
            for piece in out["status"].addressable_shards:
                shards[str(piece.device)] = int(piece.data.shape[0])
        outs.append(_from_mesh(out))
        if report is not None:
            report(len(outs), min(len(outs) * chunk, n_points))

    for i in range(n_chunks):
        piece = {k: v[i * chunk : (i + 1) * chunk] for k, v in pad.items()}
        pending.append(runner.launch(piece))
        if len(pending) == 2:  # keep one chunk queued while the previous one finishes
            collect(pending.pop(0))
    while pending:
        collect(pending.pop(0))
    return outs, shards


def _compiled(plan, devices, base_tree, values, lanes, budget, *, adjustable):
    """The compiled chunk function for ``lanes`` points, one executable per device.

    Every executable is compiled from the same single-device HLO module (the jitted
    :func:`_chunk_function`, traced once), differing only in the device it is bound
    to, so that every device runs the same code. The per-point memory comes from
    XLA's ``memory_analysis`` of the compiled chunk; if a chunk would exceed
    ``budget`` bytes per device, the lanes are halved and the chunk recompiled
    (``adjustable``). The devices' executables compile concurrently where the host
    has cores to spare (XLA releases the GIL) and are cached (LRU) per device; N
    devices cost N compiles of the same module, once per process.
    """
    fn = _chunk_function(plan)

    def key_of(device, lanes):
        return (
            plan,
            "per_device",
            device.id,
            lanes,
            jax.tree_util.tree_structure(base_tree),
            tuple(jnp.shape(x) for x in jax.tree_util.tree_leaves(base_tree)),
            tuple(sorted(values)),
        )

    def lower_for(device, lanes):
        one = jax.sharding.SingleDeviceSharding(device)
        spec = {
            k: jax.ShapeDtypeStruct((lanes,), jnp.float64, sharding=one) for k in values
        }
        base_spec = jax.tree_util.tree_map(
            lambda x: jax.ShapeDtypeStruct(
                jnp.shape(x), jnp.result_type(x), sharding=one
            ),
            base_tree,
        )
        return fn.lower(base_spec, spec)

    def compile_all(devs, lanes):
        # Lower in this thread (tracing is not thread-safe), compile in a pool.
        lowered = [lower_for(d, lanes) for d in devs]
        if len(lowered) == 1:
            return [lowered[0].compile()]
        # XLA's CPU compiler already splits its code generation over threads: on a
        # small host, concurrent compiles only contend (measured on 2 cores: 3
        # compiles in 2 threads took 1.4x the serial time).
        workers = min(len(lowered), max(1, (os.cpu_count() or 1) // 2))
        if workers == 1:
            return [lw.compile() for lw in lowered]
        with concurrent.futures.ThreadPoolExecutor(workers) as pool:
            return list(pool.map(lambda lw: lw.compile(), lowered))

    t0 = time.perf_counter()
    compiled_any = False
    while True:
        missing = [d for d in devices if key_of(d, lanes) not in _COMPILED]
        if not missing:
            break
        compiled_any = True
        built = compile_all(missing, lanes)
        per_point = _per_point_bytes(built[0], lanes)
        if adjustable and per_point and lanes > 1 and per_point * lanes > budget:
            lanes = max(1, lanes // 2)
            continue
        for d, c in zip(missing, built, strict=True):
            _COMPILED[key_of(d, lanes)] = (c, per_point)
        break
    per_point = _COMPILED[key_of(devices[0], lanes)][1]
    executables = []
    for d in devices:
        _COMPILED.move_to_end(key_of(d, lanes))
        executables.append(_COMPILED[key_of(d, lanes)][0])
    while len(_COMPILED) > _COMPILED_MAX:
        _COMPILED.popitem(last=False)
    compile_s = time.perf_counter() - t0 if compiled_any else 0.0
    return executables, compile_s, per_point, lanes


def _per_point_bytes(compiled, lanes: int) -> int | None:
    """Bytes per point (on one device) from XLA's ``memory_analysis``, if reported."""
    try:
        ma = compiled.memory_analysis()
        total = (
            ma.temp_size_in_bytes + ma.argument_size_in_bytes + ma.output_size_in_bytes
        )
        return int(math.ceil(total / lanes))
    except Exception:  # noqa: BLE001 - not every backend reports it
        return None


def _compiled_spmd(plan, mesh, base_tree, values, lanes, budget, *, adjustable):
    """The compiled SPMD chunk function for ``lanes`` points per device (cached).

    One compile, by XLA's SPMD partitioner, of :func:`_spmd_chunk_function` for the
    whole mesh (every process compiles the same program for all devices). Memory
    and the halving of ``lanes`` as in :func:`_compiled` (``memory_analysis`` of an
    SPMD executable is per device).
    """
    n_dev = mesh.devices.size
    t0 = time.perf_counter()
    compiled_any = False
    while True:
        key = (
            plan,
            "spmd",
            tuple(d.id for d in mesh.devices.flat),
            lanes,
            jax.tree_util.tree_structure(base_tree),
            tuple(jnp.shape(x) for x in jax.tree_util.tree_leaves(base_tree)),
            tuple(sorted(values)),
        )
        hit = _COMPILED.get(key)
        if hit is not None:
            break
        compiled_any = True
        points = NamedSharding(mesh, P("points"))
        replicated = NamedSharding(mesh, P())
        spec = {
            k: jax.ShapeDtypeStruct((lanes * n_dev,), jnp.float64, sharding=points)
            for k in values
        }
        base_spec = jax.tree_util.tree_map(
            lambda x: jax.ShapeDtypeStruct(
                jnp.shape(x), jnp.result_type(x), sharding=replicated
            ),
            base_tree,
        )
        compiled = _spmd_chunk_function(plan, mesh).lower(base_spec, spec).compile()
        per_point = _per_point_bytes(compiled, lanes)
        if adjustable and per_point and lanes > 1 and per_point * lanes > budget:
            lanes = max(1, lanes // 2)
            continue
        _COMPILED[key] = (compiled, per_point)
        break
    _COMPILED.move_to_end(key)
    compiled, per_point = _COMPILED[key]
    while len(_COMPILED) > _COMPILED_MAX:
        _COMPILED.popitem(last=False)
    compile_s = time.perf_counter() - t0 if compiled_any else 0.0
    return compiled, compile_s, per_point, lanes


# ------------------------------------------------------------------------------------
# Accuracy of fixed steps


def compare_tables(test: SweepTable, reference: SweepTable) -> dict:
    """Metric-by-metric deviation of one sweep from another over the same points.

    Returns:
        ``{"points", "ok_mismatch", "metrics": {name: {"max_abs", "max_rel",
        "index"}}, "max_rel"}``: ``max_rel`` is ``|test − reference| /
        max(|reference|, scale)`` with ``scale`` = 1e-6 × the metric's largest
        magnitude, over the points ok in both; ``ok_mismatch`` counts points ok in
        only one of them.
    """
    if len(test) != len(reference):
        raise DifffunInputError("compare_tables needs two sweeps over the same points")
    both = test.ok & reference.ok
    out = {
        "points": len(test),
        "ok_mismatch": int(np.sum(test.ok != reference.ok)),
        "metrics": {},
    }
    worst = 0.0
    for m in test.metrics:
        if m not in reference.columns:
            continue
        x, y = reference[m][both], test[m][both]
        if x.size == 0:
            out["metrics"][m] = None
            continue
        d = np.abs(y - x)
        scale = max(1e-6 * float(np.max(np.abs(x))), 1e-300)
        rel = d / np.maximum(np.abs(x), scale)
        i = int(np.argmax(rel))
        out["metrics"][m] = {
            "max_abs": float(d.max()),
            "max_rel": float(rel[i]),
            "index": int(np.flatnonzero(both)[i]),
        }
        worst = max(worst, float(rel[i]))
    out["max_rel"] = worst
    return out


def fixed_step_deviation(
    base: Scenario,
    points,
    fixed_dt: float,
    *,
    metrics: Sequence[str] | None = None,
    reference: SolverOptions | None = None,
    **kwargs,
) -> dict:
    """How far a fixed-step sweep is from the adaptive one, metric by metric.

    Runs :func:`sweep` twice on the same points: with the reference options (default:
    the scenario's, adaptive) and with constant steps of ``fixed_dt`` (s) of the same
    solver. Use it before a large fixed-step sweep, on a few points that include the
    stiffest (shortest wires): a step too large for them shows up as ``ok_mismatch``
    (unstable, non-finite) or as a large ``max_rel``.

    Returns:
        :func:`compare_tables` of the fixed-step sweep against the reference, plus
        ``fixed_dt``, ``fixed_steps`` and ``reference_mean_steps`` (solver steps per
        point) and both sweeps' sims/s.

    Measured (experiments/bench_batch.py: case A, cycloidal capstan stop, a 16 x 4
    grid over wire_length_1 = 39...1283 m and passengers_1 = 0...150, all 13 metrics
    with the peaks along the steps, against adaptive Tsit5 at rtol = atol = 1e-9):

    * fixed_dt = 0.05 s: every metric within 1.4e-4 (relative);
    * fixed_dt = 0.1 s: peaks, tensions, torque and jerks within 3.4e-3, residual
      amplitudes within 1.6e-2, stop distances within 2.7e-10, i.e. as close as the
      adaptive solve at rtol = 1e-6 is (jerks 7.3e-2, residuals 0.82 of a sub-um
      amplitude) at 3x its speed;
    * fixed_dt = 0.2 s: unstable for the 39 m wire (deviations ~1e12) while staying
      finite, so check the deviation, not only ``ok``.
    """
    ref_opts = base.options if reference is None else reference
    if ref_opts.fixed_dt is not None:
        raise DifffunInputError(
            "the reference run of fixed_step_deviation must be adaptive"
        )
    fixed = dataclasses.replace(ref_opts, fixed_dt=float(fixed_dt))
    a = sweep(base, points, metrics=metrics, options=ref_opts, **kwargs)
    b = sweep(base, points, metrics=metrics, options=fixed, **kwargs)
    out = compare_tables(b, a)
    out.update(
        fixed_dt=float(fixed_dt),
        fixed_steps=b.info["mean_steps"],
        reference_mean_steps=a.info["mean_steps"],
        reference_sims_per_s=a.info["sims_per_s"],
        fixed_sims_per_s=b.info["sims_per_s"],
    )
    return out
