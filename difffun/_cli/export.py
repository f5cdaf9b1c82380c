"""``difffun export``: a tuned law to the machine, as a capstan set-point table.

    difffun export LAW.toml --cycle 0.01 --format csv|json|c|st [--out FILE]

``LAW.toml`` is any scenario file (the law ``difffun tune`` writes is one): the table
is the capstan motion (time, angle, speed, acceleration) at the PLC cycle time, over
the scenario's run; a law imposed on a car goes through the planner first.
"""

from __future__ import annotations

import os

from .._export import SETPOINT_FORMATS, render_setpoints, setpoint_table
from .._io import write_text
from .._scenario import load_scenario

__all__ = ["add_parser"]

_EXT = {"csv": ".csv", "json": ".json", "c": ".h", "st": ".st"}


def add_parser(sub) -> None:
    """Register ``difffun export`` on an argparse sub-parsers object."""
    p = sub.add_parser(
        "export", help="a law's capstan set-point table for a PLC (CSV, JSON, C, ST)",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("scenario", help="scenario or tuned-law TOML file")
    p.add_argument("--cycle", type=float, default=0.01, help="PLC cycle time, s")
    p.add_argument("--format", choices=SETPOINT_FORMATS, default="csv",
                   help="csv, json, a C header (c) or IEC 61131-3 Structured Text (st)")
    p.add_argument("--out", default=None,
                   help="output file (default: the scenario's name with the format's "
                   "extension, in results/export)")
    p.set_defaults(func=_cmd_export)


def _cmd_export(args) -> int:
    sc = load_scenario(args.scenario)
    name = os.path.splitext(os.path.basename(args.scenario))[0]
    out = args.out or os.path.join("results", "export", name + _EXT[args.format])
    table = setpoint_table(sc, args.cycle)
    text = render_setpoints(table, args.format, cycle=args.cycle, source=name)
    write_text(out, text)
    print(f"{name}: {len(table['t'])} set points every {args.cycle:g} s; wrote {out}")
    return 0
