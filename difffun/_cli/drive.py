"""``difffun drive``: drive-train audit of a scenario, ideal or closed loop (issue 7).

    difffun drive SCENARIO.toml [--controller ideal|pi|energy] [--out DIR]

The scenario TOML is the usual one (``[params]``, ``[initial]``, ``[law]``, ``[run]``,
and the plant tables ``[track]``, ``[wires]``, ``[gearbox]``), plus optional drive
tables:

* ``[motor] max_torque`` (N m at the motor shaft) and ``max_power`` (W). Default for
  the closed loops: 1.2 × the ideal run's peak motor torque, no power limit.
* ``[mesh] module`` (m), ``teeth``, ``pressure_angle``, ``helix_angle`` (rad) and
  ``shaft`` (``"capstan"`` or ``"motor"``): the gear mesh whose forces to report.
* ``[wire] breaking_load`` (N): the wire's minimum breaking force.
* ``[controller]``: gains of the chosen controller (the field names of
  :class:`~difffun.SpeedPI` or :class:`~difffun.EnergyShapingStop`).

The ideal run is the scenario's own law (capstan kinematics or the planner). ``pi``
tracks the capstan speed of the ideal run with a PI loop; ``energy`` stops car 1 with
the energy-shaping controller at the ideal run's stop position. Writes
``DIR/summary.json`` (the drive engineer's summary and the core metrics, of the
controlled run and of the ideal one), ``DIR/drive.csv``, ``DIR/audit.png`` (stacked
power terms) and ``DIR/drive.png`` (torque, speed and power with the motor limits).
"""

from __future__ import annotations

import os

import numpy as np

from .._drive import run_drive
from .._engine.solution import COLUMN_UNITS
from .._io import OutputSet
from .._scenario import DRIVE_CONTROLLERS, parse_drive_tables, parse_scenario, read_toml
from ..plotting import plot_audit, plot_drive

__all__ = ["add_parser"]


def add_parser(sub) -> None:
    p = sub.add_parser(
        "drive",
        help="drive-train audit: motor torque/power, energy, mesh forces, closed loops",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--controller", choices=DRIVE_CONTROLLERS, default="ideal")
    p.add_argument("--out", default=os.path.join("results", "drive"))
    p.set_defaults(func=_cmd_drive)


def _clean(d):
    return {k: (float(v) if np.isfinite(v) else None) for k, v in d.items()}


def _summary(run, sc) -> dict:
    limits = run.limits
    summary = {
        "controller": run.controller,
        "drive": _clean(run.audit.summary),
        "metrics": _clean(run.solution.metrics()),
        "ideal": {"drive": _clean(run.ideal_audit.summary),
                  "metrics": _clean(run.ideal.metrics())},
        "motor_limits": None if limits is None else {
            "max_torque": float(limits.max_torque),
            "max_power": float(limits.max_power) if np.isfinite(limits.max_power) else None,
        },
        "initial_speed": float(sc.initial_speed),
        "params": sc.params.to_dict(),
        "plant_options": sc.params.options_dict(),
        **run.tracking(),
    }
    if run.solution.slack is not None:
        summary["slack_intervals"] = run.solution.slack.to_dict()
    return summary


def _cmd_drive(args) -> int:
    name = os.path.splitext(os.path.basename(args.scenario))[0]
    doc, setup = parse_drive_tables(read_toml(args.scenario), args.controller)
    sc = parse_scenario(doc, source=name)
    run = run_drive(sc, args.controller, setup)
    summary, sol, aud = _summary(run, sc), run.solution, run.audit
    title = f"{name}: {args.controller}"
    out = args.out
    outputs = OutputSet()
    outputs.table(os.path.join(out, "drive.csv"), sol.columns(), COLUMN_UNITS, "--out")
    outputs.add(os.path.join(out, "audit.png"),
                lambda tmp: plot_audit(aud, tmp, title=title), "--out")
    outputs.add(os.path.join(out, "drive.png"),
                lambda tmp: plot_drive(sol, aud, run.limits, tmp, title=title), "--out")
    outputs.json(os.path.join(out, "summary.json"), summary, "--out")
    outputs.write()
    d = summary["drive"]
    print(
        f"{name} ({args.controller}): motor peak {d['motor_peak_torque']:.0f} N m, "
        f"peak power {d['peak_power'] / 1e3:.1f} kW, drawn {d['energy_drawn'] / 1e3:.1f} kJ, "
        f"min tension {d['min_tension'] / 1e3:.1f} kN; wrote {args.out}"
    )
    return 0
