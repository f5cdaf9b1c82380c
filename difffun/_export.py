"""Export a law to the machine: the capstan set-point table at a PLC cycle time.

A drive controller (PLC) runs a speed or position loop on the capstan at a fixed cycle
time. :func:`setpoint_table` samples the capstan motion a scenario's law asks for —
the law itself where it is imposed on the capstan, or the capstan law the planner finds
where it is imposed on a car — at that cycle, and :func:`render_setpoints` writes it as
CSV, JSON, a C header or an IEC 61131-3 Structured Text array declaration.
"""

from __future__ import annotations

import json

import numpy as np

from ._errors import DifffunInputError
from ._scenario import Scenario

__all__ = ["SETPOINT_COLUMNS", "SETPOINT_FORMATS", "setpoint_table", "render_setpoints"]

#: The set-point table's columns and units.
SETPOINT_COLUMNS = {
    "t": "s",
    "capstan_angle": "rad",
    "capstan_speed": "rad/s",
    "capstan_acceleration": "rad/s^2",
}
SETPOINT_FORMATS = ("csv", "json", "c", "st")
_MAX_ROWS = 10_000_000


def setpoint_table(scenario: Scenario, cycle: float) -> dict[str, np.ndarray]:
    """The capstan set points of ``scenario`` every ``cycle`` seconds.

    Args:
        scenario: a :class:`~difffun.Scenario`; its law on the capstan is sampled
            directly, a law on a car goes through the planner (the capstan law that
            makes that car follow it), over the scenario's run.
        cycle: the PLC cycle time, s (> 0, at most the run's duration).

    Returns:
        ``{column: array}`` for :data:`SETPOINT_COLUMNS` (angle Θ in rad, RΘ/R, from
        Θ = 0 at t = 0). Where the planner's capstan speed jumps (a law whose
        acceleration steps), the table holds the sampled values; the jump happens
        between two cycles.
    """
    cycle = float(cycle)
    duration = float(scenario.duration)
    if not (cycle > 0) or cycle > duration:
        raise DifffunInputError(
            f"--cycle: the PLC cycle time must be in (0, {duration:g}] s (the run's "
            f"duration); got {cycle:g}"
        )
    n = int(round(duration / cycle)) + 1
    if n > _MAX_ROWS:
        raise DifffunInputError(
            f"--cycle: {n:,} rows at {cycle:g} s over {duration:g} s is over the "
            f"{_MAX_ROWS:,}-row limit; use a longer cycle"
        )
    t = np.arange(n) * cycle
    R = float(scenario.params.capstan_radius)
    if scenario.on == "capstan":
        k = scenario.law.kinematics(t, scenario.initial_speed)
        angle, speed, acc = (np.asarray(x) / R for x in (k.position, k.speed,
                                                          k.acceleration))
    else:
        sol = scenario.run(dt_save=cycle, duration=float(t[-1]))
        angle, speed, acc = (np.asarray(x) for x in (
            sol.capstan_angle, sol.capstan_speed, sol.capstan_acceleration))
    return {"t": t, "capstan_angle": angle, "capstan_speed": speed,
            "capstan_acceleration": acc}


def _c_array(name: str, values) -> str:
    body = ",\n".join(
        "    " + ", ".join(f"{v:.17g}" for v in values[i:i + 4])
        for i in range(0, len(values), 4)
    )
    return f"static const double {name}[DIFFFUN_SETPOINTS] = {{\n{body}\n}};\n"


def _st_array(name: str, values) -> str:
    body = ",\n".join(
        "        " + ", ".join(f"{v:.17g}" for v in values[i:i + 4])
        for i in range(0, len(values), 4)
    )
    return (f"    {name} : ARRAY[0..{len(values) - 1}] OF LREAL := [\n{body}\n"
            "    ];\n")


def render_setpoints(table: dict, fmt: str, *, cycle: float, source: str = "") -> str:
    """The set-point table as text: ``"csv"``, ``"json"``, ``"c"`` (a C header of
    ``static const double`` arrays) or ``"st"`` (IEC 61131-3 Structured Text,
    ``VAR_GLOBAL CONSTANT`` arrays of LREAL). Numbers keep 17 significant digits."""
    if fmt not in SETPOINT_FORMATS:
        raise DifffunInputError(
            f"--format: unknown format {fmt!r}; choose one of {', '.join(SETPOINT_FORMATS)}"
        )
    cols = list(SETPOINT_COLUMNS)
    n = len(table["t"])
    units = ", ".join(f"{c} [{u}]" for c, u in SETPOINT_COLUMNS.items())
    if fmt == "csv":
        lines = [",".join(cols)]
        lines += [",".join(f"{table[c][i]:.17g}" for c in cols) for i in range(n)]
        return "\n".join(lines) + "\n"
    if fmt == "json":
        return json.dumps({
            "source": source, "cycle_s": cycle, "units": SETPOINT_COLUMNS,
            "columns": {c: [float(v) for v in table[c]] for c in cols},
        }, indent=1) + "\n"
    head = (f"difffun capstan set points of {source or 'a scenario'}: {n} rows every "
            f"{cycle:g} s; {units}")
    if fmt == "c":
        text = (f"/* {head} */\n#ifndef DIFFFUN_SETPOINTS_H\n#define DIFFFUN_SETPOINTS_H\n"
                f"#define DIFFFUN_SETPOINTS {n}\n#define DIFFFUN_CYCLE_S {cycle:.17g}\n")
        text += "".join(_c_array(c, table[c]) for c in cols)
        return text + "#endif\n"
    text = f"(* {head} *)\nVAR_GLOBAL CONSTANT\n    cycle_s : LREAL := {cycle:.17g};\n"
    text += "".join(_st_array(c, table[c]) for c in cols)
    return text + "END_VAR\n"
