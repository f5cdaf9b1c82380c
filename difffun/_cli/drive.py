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

import dataclasses
import os
import tomllib

import jax.numpy as jnp
import numpy as np

from .._engine.audit import audit
from .._engine.closed_loop import ClosedLoop, EnergyShapingStop, SpeedPI
from .._engine.simulate import simulate
from .._errors import DifffunInputError
from .._io import write_json
from .._plant.drivetrain import GearMesh, MotorLimits
from .._scenario import _number, parse_scenario
from ..plotting import plot_audit, plot_drive

__all__ = ["add_parser", "run_drive"]

_SHAFTS = ("capstan", "motor")


def add_parser(sub) -> None:
    p = sub.add_parser(
        "drive",
        help="drive-train audit: motor torque/power, energy, mesh forces, closed loops",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--controller", choices=("ideal", "pi", "energy"), default="ideal")
    p.add_argument("--out", default=os.path.join("results", "drive"))
    p.set_defaults(func=_cmd_drive)


def _table(doc, name, allowed):

    t = doc.pop(name, {})
    if not isinstance(t, dict):
        raise DifffunInputError(f"[{name}] must be a table")
    for key in t:
        if key not in allowed:
            raise DifffunInputError(
                f"unknown key {key!r} in [{name}]; allowed: {', '.join(allowed)}"
            )
    return t


def _num(table, key, value, unit):

    return _number(table, key, value, unit)


def run_drive(doc: dict, controller: str = "ideal", source: str = "scenario"):
    """Run the drive study of a parsed TOML document; return (summary dict, writer)."""



    doc = dict(doc)
    motor = _table(doc, "motor", ("max_torque", "max_power"))
    mesh_t = _table(doc, "mesh", ("module", "teeth", "pressure_angle", "helix_angle", "shaft"))
    wire = _table(doc, "wire", ("breaking_load",))
    gains_fields = {
        "pi": [f.name for f in dataclasses.fields(SpeedPI) if f.name != "reference"],
        "energy": [f.name for f in dataclasses.fields(EnergyShapingStop)],
        "ideal": [],
    }[controller]
    ctrl = _table(doc, "controller", tuple(gains_fields))
    sc = parse_scenario(doc, source=source)
    shaft = mesh_t.pop("shaft", "capstan")
    if shaft not in _SHAFTS:
        raise DifffunInputError("[mesh] shaft must be \"capstan\" or \"motor\"")
    mesh = GearMesh(**{k: _num("mesh", k, v, "-") for k, v in mesh_t.items()}) if mesh_t else None
    brk = wire.get("breaking_load")
    if brk is not None:
        brk = _num("wire", "breaking_load", brk, "N")
        if brk <= 0:
            raise DifffunInputError("[wire] breaking_load must be > 0 N")

    ideal = sc.run(audit=True)
    ideal_audit = audit(ideal, mesh=mesh, mesh_on=shaft, breaking_load=brk)
    gains = {k: _num("controller", k, v, "-") for k, v in ctrl.items()}
    limits = None
    if controller == "ideal":
        sol, aud = ideal, ideal_audit
    else:
        max_torque = _num("motor", "max_torque", motor.get(
            "max_torque", 1.2 * ideal_audit.summary["motor_peak_torque"]), "N m")
        max_power = (
            _num("motor", "max_power", motor["max_power"], "W")
            if "max_power" in motor else float("inf")
        )
        if not (max_torque > 0 and max_power > 0):
            raise DifffunInputError("[motor] max_torque (N m) and max_power (W) must be > 0")
        limits = MotorLimits(max_torque=max_torque, max_power=max_power)
        duration = sc.duration
        if controller == "pi":
            law = SpeedPI(ideal.capstan_law(), **gains)
        else:
            gains.setdefault("target", float(ideal.car1_position[-1]))
            gains.setdefault("stop_time", float(ideal.end_time))
            law = EnergyShapingStop(**gains)
            duration = max(duration, 30.0)
        sol = simulate(sc.params, sc.initial_speed, ClosedLoop(law, limits),
                       duration=duration, options=sc.options, audit=True)
        aud = audit(sol, mesh=mesh, mesh_on=shaft, breaking_load=brk)

    def clean(d):
        return {k: (float(v) if np.isfinite(v) else None) for k, v in d.items()}

    summary = {
        "controller": controller,
        "drive": clean(aud.summary),
        "metrics": clean(sol.metrics()),
        "ideal": {"drive": clean(ideal_audit.summary), "metrics": clean(ideal.metrics())},
        "motor_limits": None if limits is None else {
            "max_torque": float(limits.max_torque),
            "max_power": float(limits.max_power) if np.isfinite(limits.max_power) else None,
        },
        "initial_speed": float(sc.initial_speed),
        "params": sc.params.to_dict(),
    }
    if controller == "pi":
        ref = ideal.capstan_speed
        n = min(ref.shape[0], sol.capstan_speed.shape[0])
        err = jnp.max(jnp.abs(sol.capstan_speed[:n] - ref[:n])) / jnp.max(jnp.abs(ref))
        summary["speed_error"] = float(err)
    if controller == "energy":
        summary["stop_error"] = float(sol.car1_position[-1] - law.target)
    if sol.slack is not None:
        summary["slack_intervals"] = sol.slack.to_dict()

    def write(out):

        os.makedirs(out, exist_ok=True)
        sol.to_csv(os.path.join(out, "drive.csv"))
        plot_audit(aud, os.path.join(out, "audit.png"), title=f"{source}: {controller}")
        plot_drive(sol, aud, limits, os.path.join(out, "drive.png"),
                   title=f"{source}: {controller}")
        write_json(os.path.join(out, "summary.json"), summary)

    return summary, write


def _cmd_drive(args) -> int:


    try:
        with open(args.scenario, "rb") as f:
            doc = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise DifffunInputError(f"{args.scenario}: not valid TOML ({e})") from e
    name = os.path.splitext(os.path.basename(args.scenario))[0]
    summary, write = run_drive(doc, args.controller, source=name)
    write(args.out)
    d = summary["drive"]
    print(
        f"{name} ({args.controller}): motor peak {d['motor_peak_torque']:.0f} N m, "
        f"peak power {d['peak_power'] / 1e3:.1f} kW, drawn {d['energy_drawn'] / 1e3:.1f} kJ, "
        f"min tension {d['min_tension'] / 1e3:.1f} kN; wrote {args.out}"
    )
    return 0
