"""`difffun sweep`: a scenario over a grid of parameters; CSV, summary and heatmaps.

Example::

    difffun sweep scenario.toml --grid wire_length_1=39:1283:64 \
        --grid passengers_1=0:150:16 --out results/sweep

``--grid NAME=START:STOP:N`` is N evenly spaced values from START to STOP (both
included); ``NAME=V1,V2,...`` lists values; ``NAME=V`` is one value. Names: any
parameter, ``initial_speed`` and ``law.<field>`` of the scenario's law. Several
``--grid`` options make the Cartesian product (the first varies slowest).

Sweeping one of the two wire lengths moves the stop position along the track: by
default (``--keep-total-length``, on when exactly one wire length is swept) the other
one follows as total − swept, and is a column of sweep.csv. ``--no-keep-total-length``
keeps it at the scenario's value instead.

Writes ``OUT/sweep.csv`` (one row per point: parameters, ``ok``, metrics,
``num_steps``, ``status``), ``OUT/summary.json`` (points, wall time, sims/s, devices,
worst point per metric, infeasible and failed points) and, for a 2-D sweep,
``OUT/heatmap.png`` (one panel per metric, the worst point marked; ``OUT/sweep.png``
with one curve per metric for a 1-D sweep).
Everything is computed before anything is written; each file is written atomically.

The points are sharded over every device JAX sees (``--devices N``: the first N).
``--dispatch per_device`` (the default) runs the same single-device program on every
device: results bit-identical whatever the device count, one compile per device.
``--dispatch spmd`` runs one ``shard_map`` program over the device mesh, compiled once
by XLA's SPMD partitioner: results agree to ~1e-11 relative, not bit for bit. On a
CPU-only machine JAX sees one device unless the environment sets
``XLA_FLAGS=--xla_force_host_platform_device_count=<cores>`` before the command starts
(``import difffun`` starts JAX, so the command cannot do it itself).
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time

import jax
import numpy as np

from .._batch.batch import sweep
from .._batch.points import grid
from .._errors import DifffunInputError
from .._io import OutputSet
from .._scenario import load_scenario
from ..plotting import plot_sweep, save_figure

__all__ = ["add_parser", "main", "parse_grid"]


def add_parser(sub) -> None:
    """Register ``difffun sweep`` on an argparse sub-parsers object."""
    p = sub.add_parser(
        "sweep",
        help="run a scenario over a grid of parameters (CSV, summary, heatmaps)",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="NAME=START:STOP:N",
        help="an axis of the grid (repeat for a product); NAME=V1,V2,... lists values",
    )
    p.add_argument(
        "--metrics",
        default=None,
        help="comma-separated metric names (default: all of difffun.METRIC_NAMES)",
    )
    p.add_argument("--fixed-dt", type=float, default=None, help="constant step, s")
    p.add_argument(
        "--dt-save",
        type=float,
        default=None,
        help="peaks over samples every DT_SAVE s (default: along the solver's steps)",
    )
    p.add_argument("--rtol", type=float, default=None, help="overrides [run] rtol")
    p.add_argument("--atol", type=float, default=None, help="overrides [run] atol")
    p.add_argument("--max-steps", type=int, default=None, help="overrides [run]")
    keep = p.add_mutually_exclusive_group()
    keep.add_argument(
        "--keep-total-length",
        dest="keep_total_length",
        action="store_true",
        default=None,
        help="the other wire length follows total - swept (default with one swept)",
    )
    keep.add_argument(
        "--no-keep-total-length", dest="keep_total_length", action="store_false"
    )
    p.add_argument("--engine", default="auto", choices=("auto", "fast", "core"))
    p.add_argument("--devices", type=int, default=None, help="use the first N devices")
    p.add_argument(
        "--dispatch",
        default="per_device",
        choices=("per_device", "spmd"),
        help="per_device: the same single-device program on every device "
        "(bit-identical across device counts, one compile per device); spmd: one "
        "shard_map program over the mesh (one compile, agrees to ~1e-11)",
    )
    p.add_argument("--chunk-size", type=int, default=None, help="points per call")
    p.add_argument("--no-progress", dest="progress", action="store_false")
    p.add_argument("--out", default=os.path.join("results", "sweep"))
    p.set_defaults(func=main)


def parse_grid(specs: list[str]) -> dict[str, np.ndarray]:
    """``["name=start:stop:n", "name=v1,v2", ...]`` -> ordered ``{name: values}``.

    Raises:
        DifffunInputError: a malformed axis, a bad range, a repeated name.
    """
    axes: dict[str, np.ndarray] = {}
    for spec in specs:
        name, sep, rest = spec.partition("=")
        name = name.strip()
        if not sep or not name or not rest.strip():
            raise DifffunInputError(
                f"bad --grid {spec!r}: write NAME=START:STOP:N or NAME=V1,V2,..."
            )
        if name in axes:
            raise DifffunInputError(f"grid axis {name} is given twice")
        axes[name] = _axis(name, rest.strip())
    if not axes:
        raise DifffunInputError(
            "give at least one --grid NAME=START:STOP:N (e.g. passengers_1=0:150:16)"
        )
    return axes


def _float(name: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise DifffunInputError(f"grid axis {name}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise DifffunInputError(f"grid axis {name}: {text!r} is not a finite number")
    return value


def _axis(name: str, text: str) -> np.ndarray:
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise DifffunInputError(
                f"grid axis {name}={text}: a range is START:STOP:N (N points, both "
                "ends included)"
            )
        start, stop = _float(name, parts[0]), _float(name, parts[1])
        try:
            n = int(parts[2])
        except ValueError:
            raise DifffunInputError(
                f"grid axis {name}={text}: N must be a whole number of points; got "
                f"{parts[2]!r}"
            ) from None
        if n < 1:
            raise DifffunInputError(f"grid axis {name}={text}: N must be >= 1; got {n}")
        if n == 1 and start != stop:
            raise DifffunInputError(
                f"grid axis {name}={text}: one point cannot span {start:g} to "
                f"{stop:g}; use N >= 2 or NAME=VALUE"
            )
        return np.linspace(start, stop, n)
    return np.asarray([_float(name, v) for v in text.split(",") if v.strip()])


def _cpu_note(devices) -> str | None:
    """A hint when a multi-core host runs the sweep on one CPU device."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count() or 1
    if devices[0].platform != "cpu" or len(devices) > 1 or cores < 2:
        return None
    return (
        f"JAX sees one CPU device on this {cores}-core host: export XLA_FLAGS="
        f"--xla_force_host_platform_device_count={cores} before running to shard the "
        "sweep over every core"
    )


def main(args) -> int:
    """Run ``difffun sweep`` for parsed ``args``; returns the exit code."""
    t0 = time.perf_counter()
    axes = parse_grid(args.grid)
    base = load_scenario(args.scenario)  # sweep() checks the axis names
    metrics = None
    if args.metrics:
        metrics = [m.strip() for m in args.metrics.split(",") if m.strip()]
    changes = {}
    for key in ("rtol", "atol", "max_steps", "fixed_dt"):
        value = getattr(args, key)
        if value is not None:
            changes[key] = value
    try:
        options = dataclasses.replace(base.options, **changes)
    except ValueError as e:
        raise DifffunInputError(f"solver options: {e}") from None
    devices = jax.devices()
    if args.devices is not None:
        if not 1 <= args.devices <= len(devices):
            raise DifffunInputError(
                f"the number of devices must be between 1 and {len(devices)} (what JAX "
                "sees)"
            )
        devices = devices[: args.devices]
    note = _cpu_note(devices) if args.devices is None else None
    table = sweep(
        base,
        grid(axes),
        metrics=metrics,
        dt_save=args.dt_save,
        options=options,
        keep_total_length=args.keep_total_length,
        engine=args.engine,
        chunk_size=args.chunk_size,
        devices=devices,
        dispatch=args.dispatch,
        progress=None if args.progress and not args.quiet else False,
    )
    figure = (plot_sweep(table) if table.shape is not None and len(table.axes) in (1, 2)
              else None)
    wall = time.perf_counter() - t0
    summary = _summary(table, args, wall, note)

    # Everything computed: now write.

    if jax.process_index() == 0:
        outputs = OutputSet().add(os.path.join(args.out, "sweep.csv"), table.to_csv,
                                  "--out")
        if figure is not None:
            name = "sweep.png" if len(table.axes) == 1 else "heatmap.png"
            outputs.add(os.path.join(args.out, name),
                        lambda tmp: save_figure(figure, tmp), "--out")
        outputs.json(os.path.join(args.out, "summary.json"), summary, "--out")
        outputs.write()
    info = table.info
    bad = len(table) - info["ok"]
    print(
        f"{len(table)} points ({info['ok']} ok"
        + (f", {bad} not: see summary.json" if bad else "")
        + f") in {info['run_s']:.2f} s ({info['sims_per_s']:,.0f} sims/s on "
        f"{len(info['devices'])} {info['platform']} device(s); compile "
        f"{info['compile_s']:.1f} s); wrote {args.out}"
    )
    if note:
        print(f"difffun: note: {note}", file=sys.stderr)
    for key, item in info["invalid"].items():
        print(
            f"difffun: warning: {item['count']} infeasible point(s) ({key}), e.g. "
            f"point {item['first_index']}: {item['message']}",
            file=sys.stderr,
        )
    return 0


def _summary(table, args, wall: float, note: str | None) -> dict:
    info = dict(table.info)
    status = [str(s) for s in table["status"]]
    failed = [
        {
            "index": i,
            "status": status[i],
            **{p: float(table[p][i]) for p in table.parameters},
        }
        for i in range(len(table))
        if status[i] not in ("ok",) and not status[i].startswith("invalid")
    ][:20]
    summary = {
        "scenario": os.path.abspath(args.scenario),
        "points": len(table),
        "ok": info["ok"],
        "failed": info["failed"],
        "failed_points": failed,
        "invalid": info["invalid"],
        "grid": {k: [float(x) for x in v] for k, v in (table.axes or {}).items()},
        "shape": list(table.shape) if table.shape else None,
        "parameters": list(table.parameters),
        "metrics": list(table.metrics),
        "wall_time_s": wall,
        "run_time_s": info["run_s"],
        "compile_time_s": info["compile_s"],
        "sims_per_s": info["sims_per_s"],
        "devices": info["devices"],
        "devices_used": len(info["devices"]),
        "platform": info["platform"],
        "process_count": info["process_count"],
        "chunk_size": info["chunk_size"],
        "chunks": info["chunks"],
        "engine": info["engine"],
        "dispatch": info["dispatch"],
        "executables": info["executables"],
        "solver": info["solver"],
        "rtol": info["rtol"],
        "atol": info["atol"],
        "fixed_dt": info["fixed_dt"],
        "peaks": info["peaks"],
        "dt_save": info["dt_save"],
        "keep_total_length": info["keep_total_length"],
        "mean_steps": info["mean_steps"],
        "worst": table.worst(),
    }
    if note:
        summary["note"] = note
    return summary
