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
  to 1.4e-8 m on the same 13 points (measured with the earlier design of those
  peaks, every one refined; tests/test_batch_sweep.py asserts the bounds). One
  compile, and on 2 CPU devices 7-13% more sims/s than ``"per_device"`` (1024 points
  of the forward stop).

Engines. Peaks (every metric but the stop distances) are taken along the fast
engine's steps by default (``dt_save=None``), or over samples every ``dt_save`` s,
exactly as :func:`difffun.metrics` of a run with that ``dt_save``:

* ``"fast"`` (the default for explicit FSAL Runge–Kutta solvers such as the default
  ``diffrax.Tsit5()``): a metrics-only loop over the chunk. It takes the solver's
  Butcher tableau, error estimate and dense interpolant from diffrax and calls the
  same ``drive.vector_field`` / ``drive.motion`` as :func:`~difffun.simulate`: no
  model equation is written here. Peaks along the steps (``peaks.py``): the loop
  carries each operand's running maximum over the step ends and each step's cubic
  Hermite estimate of its interior extremum; for the jerks, whose estimate is one
  order less accurate, the step where it was highest, evaluated exactly after the
  loop (all 13 metrics at 0.53-0.55x the stop-distance-only throughput instead of
  0.06x sampled, bench_batch_metrics.json; at rtol 1e-10 at least 4.6x closer to 1 ms
  sampling than 10 ms sampling is; it compiles about twice as long). With
  ``dt_save``, per step it writes the interpolant at the sample times into a small
  per-point buffer; after the loop the samples are observed as ``simulate`` does and
  reduced in one pass. Asking only for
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

import dataclasses
import math
import time
from collections.abc import Callable, Sequence

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh

from .._engine.simulate import _n_samples, planner_algebraic
from .._engine.solve import SolverOptions
from .._errors import RESULTS, DifffunInputError, did_you_mean
from .._objectives import METRIC_NAMES
from .._plant import model
from .._plant.params import FunicularParams
from .._scenario import Scenario
from .dispatch import (
    _default_target,
    _estimate_point_bytes,
    _lanes_per_device,
    _memory_budget,
    _problem_function,
    _Progress,
    _run_chunks,
    _Runner,
)
from .plan import (
    _FIRST_CHECK,
    _LENGTHS,
    _ONE,
    _STATUS_NAMES,
    CORE_DT_SAVE,
    DISPATCHES,
    SAMPLES_PER_STEP,
    WORST_IS_MIN,
    _needs_samples,
    _Plan,
    _status_name,
)
from .points import Grid, _check_sweep_names, _points, grid, sweep_names
from .table import SweepTable, compare_tables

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
        dt_save: ``None`` (default): the fast engine takes the peaks along its steps:
            each signal's exact values at the step ends and its interior extremum in
            each step, estimated from the cubic Hermite interpolant of those values
            and their exact rates (within the cubic's error either side of the
            numerical solution's own peak); the jerks' estimate, one order less
            accurate, only chooses the step whose dense output is then evaluated
            exactly at a refined point (never above the numerical solution's peak).
            The core engine samples every :data:`CORE_DT_SAVE` s. A number: peaks over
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
        dispatch: how the devices run their shards (:data:`~difffun.SWEEP_DISPATCHES`).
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


def fast_engine_supports(solver) -> bool:
    """Whether the fast engine can run ``solver``: an explicit, FSAL Runge–Kutta
    method with an embedded error estimate (Tsit5, Dopri5, Dopri8, Bosh3, ...)."""
    if not isinstance(solver, diffrax.AbstractERK):
        return False
    tab = getattr(solver, "tableau", None)
    return (
        isinstance(tab, diffrax.ButcherTableau) and tab.fsal and tab.b_error is not None
    )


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
    if plan.engine == "fast" and plan.along_steps and values:
        values = {**values, _ONE: np.ones(n_points)}  # for _Lane.materialise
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
    with the peaks along the steps, against adaptive Tsit5 at rtol = atol = 1e-9;
    bench_batch.json of 2026-12-24, with the earlier design of those peaks, every
    one refined):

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
