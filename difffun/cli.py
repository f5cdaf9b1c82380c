"""The ``difffun`` command line.

Every error that comes from the user's input is printed as one line on stderr, with exit
code 2 and no traceback. Outputs are computed first and written last, each file
atomically, so a failed run leaves what was in the output folder untouched.
"""

from __future__ import annotations

import argparse
import os
import sys

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        raise _UsageError(f"{self.prog}: {message}")


class _UsageError(Exception):
    pass


def _cases(text: str) -> list[str]:
    from ._params import CASES
    from ._errors import DifffunInputError

    cases = [c.strip().upper() for c in text.split(",") if c.strip()]
    for c in cases:
        if c not in CASES:
            raise DifffunInputError(
                f"--cases: unknown case {c!r}; the paper's cases are A, B and C"
            )
    if not cases:
        raise DifffunInputError("--cases: give at least one of A, B, C")
    return cases


def _impulses(sol) -> list[dict]:
    import numpy as np

    return [
        {"t": float(t), "torque_impulse": float(i)}
        for t, i in zip(np.asarray(sol.impulse_times), np.asarray(sol.torque_impulses),
                        strict=True)
    ]


def _run_and_write(named_scenarios: dict, out: str, *, csv_prefix: str) -> dict:
    """Run every scenario, then write summary.json, CSVs and figures."""
    from ._io import write_json
    from .plotting import plot_solution

    solutions = {name: sc.run() for name, sc in named_scenarios.items()}
    first = next(iter(named_scenarios.values()))
    summary = {
        "cases": {name: sol.metrics() for name, sol in solutions.items()},
        "params": {name: sc.params.to_dict() for name, sc in named_scenarios.items()}
        if len(named_scenarios) > 1
        else first.params.to_dict(),
        "initial_speed": {name: float(sc.initial_speed) for name, sc in named_scenarios.items()},
        "torque_impulses": {name: _impulses(sol) for name, sol in solutions.items()},
    }
    os.makedirs(out, exist_ok=True)
    for name, sol in solutions.items():
        sol.to_csv(os.path.join(out, f"{csv_prefix}{name}.csv"))
        plot_solution(sol, os.path.join(out, f"{csv_prefix}{name}.png"), title=f"{name}")
    write_json(os.path.join(out, "summary.json"), summary)
    return summary


def _cmd_reproduce(args) -> int:
    from ._scenario import paper_scenario

    scenarios = {c: paper_scenario(c) for c in _cases(args.cases)}
    summary = _run_and_write(scenarios, args.out, csv_prefix="case_")
    for case, m in summary["cases"].items():
        print(
            f"case {case}: car2 peak {m['car2_peak_acceleration']:.3f} m/s^2, "
            f"wire tensions min {m['wire1_min_tension'] / 1e3:.1f} / "
            f"{m['wire2_min_tension'] / 1e3:.1f} kN, peak torque "
            f"{m['motor_peak_torque'] / 1e3:.1f} kN m"
        )
    print(f"wrote {args.out}")
    return 0


def _cmd_simulate(args) -> int:
    from ._scenario import load_scenario

    sc = load_scenario(args.scenario)
    name = os.path.splitext(os.path.basename(args.scenario))[0]
    summary = _run_and_write({name: sc}, args.out, csv_prefix="")
    m = summary["cases"][name]
    print(
        f"{name}: car1 peak {m['car1_peak_acceleration']:.3f} m/s^2, car2 peak "
        f"{m['car2_peak_acceleration']:.3f} m/s^2; wrote {args.out}"
    )
    return 0


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="difffun", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    rep = sub.add_parser("reproduce", help="the paper's cases A, B and C")
    rep.add_argument("--out", default=os.path.join("results", "reproduce"))
    rep.add_argument("--cases", default="A,B,C")
    rep.set_defaults(func=_cmd_reproduce)
    sim = sub.add_parser("simulate", help="run a scenario TOML file")
    sim.add_argument("scenario")
    sim.add_argument("--out", default=os.path.join("results", "simulate"))
    sim.set_defaults(func=_cmd_simulate)
    from . import _tune_cli

    _tune_cli.add_parser(sub)
    try:
        from .crane import _cli as crane_cli
    except ImportError:  # pragma: no cover - crane subpackage absent
        crane_cli = None
    if crane_cli is not None and hasattr(crane_cli, "add_parser"):
        crane_cli.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``difffun`` command; returns the exit code."""
    from ._errors import DifffunError, one_line

    try:
        parser = _build_parser()
        args = parser.parse_args(argv)
        if getattr(args, "func", None) is None:
            parser.print_help()
            return 2
        return int(args.func(args) or 0)
    except _UsageError as e:
        print(str(e), file=sys.stderr)
        return 2
    except (DifffunError, OSError) as e:
        print(f"difffun: error: {one_line(e)}", file=sys.stderr)
        return 2
    except RuntimeError as e:  # equinox runtime errors raised under jit
        print(f"difffun: error: {one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("difffun: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
