"""The ``difffun`` command line.

Every error that comes from the user's input is printed as one line on stderr, with exit
code 2 and no traceback. Outputs are computed first and written last, each file
atomically, so a failed run leaves what was in the output folder untouched.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import sys
import warnings

import jax
import numpy as np

from .._engine import programs
from .._engine.solution import COLUMN_UNITS
from .._errors import (
    DifffunError,
    DifffunInputError,
    DifffunWarning,
    is_check_failure,
    one_line,
)
from .._identify.identify import WINDOW, identify
from .._identify.logs import parse_noise, read_log, synthetic_log
from .._io import OutputSet, pyarrow_parquet, table_format
from .._objectives import METRIC_UNITS
from .._plant.params import (
    CASES,
    OPTION_UNITS,
    PARAM_UNITS,
    FunicularParams,
    check_names,
)
from .._scenario import load_scenario, paper_scenario
from .._version import __version__
from ..crane import _cli as crane_cli
from ..plotting import plot_identification, plot_solution
from . import drive as _drive_cli
from . import export as _export_cli
from . import sweep as _sweep_cli
from . import tune as _tune_cli

__all__ = ["main"]


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Help that shows every option's default."""


class _Parser(argparse.ArgumentParser):
    """One-line usage errors (exit 2) and the default of every option in its help."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)

    def add_argument(self, *args, **kwargs):
        optional = args and str(args[0]).startswith("-")
        if optional and not kwargs.get("help") and kwargs.get("action") not in (
            "help", "version", "store_true", "store_false"
        ):
            kwargs["help"] = "default: %(default)s"
        return super().add_argument(*args, **kwargs)

    def error(self, message):  # one line, exit 2
        raise _UsageError(f"{self.prog}: {message}")


class _UsageError(Exception):
    pass


def _cases(text: str) -> list[str]:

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

    return [
        {"t": float(t), "torque_impulse": float(i)}
        for t, i in zip(np.asarray(sol.impulse_times), np.asarray(sol.torque_impulses),
                        strict=True)
    ]


def _friction_events(sol) -> dict:
    """A stick-slip run's transitions (``Solution.friction_events``), for JSON."""
    ev = sol.friction_events
    n = int(ev.count)
    return {
        "static_friction": float(sol.params.static_friction_coefficient),
        "count": n,
        "time": [float(t) for t in np.asarray(ev.time[:n])],
        "phase": np.asarray(ev.phase[:n]).tolist(),
        "acceleration_step": np.asarray(ev.acceleration_jump[:n]).tolist(),
        "largest_acceleration_step": float(ev.largest_jump()),
    }


#: Units of summary.json's ``friction_events`` entries (stick-slip runs only).
FRICTION_EVENT_UNITS = {
    "static_friction": "-", "count": "transitions", "time": "s",
    "phase": "+1/-1 sliding forwards/backwards, 0 stuck, 2-4 imposed by the law",
    "acceleration_step": "m/s^2", "largest_acceleration_step": "m/s^2",
}


def _units() -> dict:
    """The units of everything summary.json holds (SI)."""
    return {"metrics": dict(METRIC_UNITS), "params": dict(PARAM_UNITS),
            "initial_speed": "m/s", "torque_impulses": {"t": "s",
                                                        "torque_impulse": "N m s"},
            "columns": dict(COLUMN_UNITS),
            "plant_options": dict(OPTION_UNITS)}


def _stopped(sol) -> dict:
    return {"car1": bool(sol.car1_stopped), "car2": bool(sol.car2_stopped)}


def _warn_unstopped(solutions: dict) -> None:
    """One stderr line per run whose cars have not stopped by its end: their stop
    metrics are null in summary.json, and this says why."""
    for name, sol in solutions.items():
        cars = [c for c, s in _stopped(sol).items() if not s]
        if cars:
            print(
                f"difffun: warning: {name}: {' and '.join(cars)} not stopped by the "
                f"end of the run (t = {float(sol.t[-1]):g} s; the law ends at "
                f"{float(sol.end_time):g} s): stop distance and residual amplitude "
                "are null; lengthen [run] duration",
                file=sys.stderr,
            )


def _run_and_write(
    named_scenarios: dict, out: str, *, csv_prefix: str, extra=None, fmt: str = "csv"
) -> dict:
    """Run every scenario, then write summary.json, CSVs and figures together.

    ``extra(solutions, outputs)``, if given, registers more files in the
    :class:`~difffun._io.OutputSet` after the simulations. Every path is checked and
    every file rendered before the first one replaces anything.
    """

    solutions = {name: sc.run() for name, sc in named_scenarios.items()}
    first = next(iter(named_scenarios.values()))

    def per_scenario(of_params):  # one scenario: the value itself; several: by name
        if len(named_scenarios) == 1:
            return of_params(first.params)
        return {name: of_params(sc.params) for name, sc in named_scenarios.items()}

    summary = {
        "cases": {name: sol.metrics() for name, sol in solutions.items()},
        "stopped": {name: _stopped(sol) for name, sol in solutions.items()},
        "params": per_scenario(FunicularParams.to_dict),
        "plant_options": per_scenario(FunicularParams.options_dict),
        "initial_speed": {name: float(sc.initial_speed) for name, sc in named_scenarios.items()},
        "torque_impulses": {name: _impulses(sol) for name, sol in solutions.items()},
        "units": _units(),
    }
    events = {name: _friction_events(sol) for name, sol in solutions.items()
              if sol.friction_events is not None}
    if events:  # friction_model = "stick_slip"
        summary["friction_events"] = events
        summary["units"]["friction_events"] = dict(FRICTION_EVENT_UNITS)
    outputs = OutputSet()
    for name, sol in solutions.items():
        path = os.path.join(out, f"{csv_prefix}{name}.{fmt}")
        outputs.table(path, sol.columns(), COLUMN_UNITS, "--out")
        outputs.add(
            os.path.join(out, f"{csv_prefix}{name}.png"),
            lambda tmp, sol=sol, name=name: plot_solution(sol, tmp, title=f"{name}"),
            "--out",
        )
    if extra is not None:
        extra(solutions, outputs)
    outputs.json(os.path.join(out, "summary.json"), summary, "--out")
    outputs.write()
    _warn_unstopped(solutions)
    return summary


def _cmd_reproduce(args) -> int:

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

    noise = None
    if args.noise is not None:

        noise = parse_noise(args.noise)
    if args.log is None and (noise is not None or args.seed is not None):
        raise DifffunInputError(
            "the noise and seed options need --log PATH (where to write the "
            "synthetic log)"
        )
    sc = load_scenario(args.scenario)
    name = os.path.splitext(os.path.basename(args.scenario))[0]

    def add_log(solutions, outputs):
        # A synthetic log of the run: t and the channels named in --noise (with that
        # white noise), or every column, noise-free, without --noise.

        label = os.path.splitext(os.path.basename(args.log))[0]
        log = synthetic_log(solutions[name], noise, seed=args.seed or 0, name=label)
        outputs.table(args.log, log.columns(), log.units, "--log")

    if args.format == "parquet" or (args.log is not None
                                    and table_format(args.log) == "parquet"):
        pyarrow_parquet()  # a missing optional dependency, said before the run
    if args.log is not None:  # refuse an unwritable log path before the run

        OutputSet().add(args.log, None, "--log").check()
    extra = add_log if args.log is not None else None
    summary = _run_and_write({name: sc}, args.out, csv_prefix="", extra=extra,
                             fmt=args.format)
    m = summary["cases"][name]
    print(
        f"{name}: car1 peak {m['car1_peak_acceleration']:.3f} m/s^2, car2 peak "
        f"{m['car2_peak_acceleration']:.3f} m/s^2; wrote {args.out}"
        + (f" and the log {args.log}" if args.log is not None else "")
    )
    return 0


def _cmd_identify(args) -> int:
    """Fit parameters to logs; write result.json and one figure per experiment."""

    fit = [f.strip() for f in args.fit.split(",") if f.strip()]
    if not fit:
        raise DifffunInputError(
            "fit: name at least one parameter, e.g. --fit wire_modulus"
        )
    check_names(fit, "parameter")
    noise = parse_noise(args.noise) if args.noise is not None else None
    if len(args.scenario) not in (1, len(args.logs)):
        raise DifffunInputError(
            f"scenario: give one scenario for all logs or one per log "
            f"({len(args.logs)} logs, {len(args.scenario)} scenarios)"
        )
    logs = [read_log(path, columns=args.columns) for path in args.logs]
    scenarios = [load_scenario(path) for path in args.scenario]

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # listed in the result and printed below
        result = identify(
            logs,
            scenarios,
            fit=fit,
            input=args.input,
            noise=noise,
            starts=args.starts,
            smoothing=args.smoothing,
            input_correction=args.input_correction or None,
            window=args.window or None,
        )
    # Everything is computed: now write all files together (nothing is replaced if
    # any of them fails).
    outputs = OutputSet()
    for i, name in enumerate(result.experiments):
        outputs.add(
            os.path.join(args.out, f"{name}.png"),
            lambda tmp, i=i: plot_identification(result, i, tmp),
            "--out",
        )
    outputs.json(os.path.join(args.out, "result.json"), result.to_json(), "--out")
    outputs.write()
    print(result.summary())
    print(f"wrote {os.path.join(args.out, 'result.json')}")
    if not result.converged:
        print(f"difffun: warning: the fit did not converge: {result.message}",
              file=sys.stderr)
        return 1
    return 0


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="difffun", description=__doc__.splitlines()[0])
    _global_options(parser)
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    rep = sub.add_parser("reproduce", help="the paper's cases A, B and C")
    rep.add_argument("--out", default=os.path.join("results", "reproduce"))
    rep.add_argument("--cases", default="A,B,C")
    rep.set_defaults(func=_cmd_reproduce)
    sim = sub.add_parser("simulate", help="run a scenario TOML file")
    sim.add_argument("scenario")
    sim.add_argument("--out", default=os.path.join("results", "simulate"))
    sim.add_argument("--format", choices=("csv", "mat", "parquet"), default="csv",
                     help="the trajectory file: CSV (units file beside it), MATLAB .mat"
                     " (one variable per column, plus units) or Parquet (needs pyarrow; "
                     "units in the column metadata); a --log path's extension "
                     "(.csv, .mat, .parquet) picks its format")
    sim.add_argument("--log", default=None, metavar="PATH",
                     help="also write a synthetic log of the run (model.md columns; "
                     "format by extension)")
    sim.add_argument("--noise", default=None, metavar="CH=SIGMA,...",
                     help="the log's channels and their white-noise std (SI units); "
                     "default every column, noise-free")
    sim.add_argument("--seed", type=int, default=None, help="noise seed (default 0)")
    sim.set_defaults(func=_cmd_simulate)
    ide = sub.add_parser(
        "identify", help="fit parameters to measured logs (grey-box identification)",
        description="Fit FunicularParams fields to logs; exit 0 converged, 1 not "
        "converged (result written), 2 bad input (nothing written).",
    )
    ide.add_argument("logs", nargs="+", metavar="LOG",
                     help="log files: .csv, .mat (MATLAB, one variable per column) or "
                     ".parquet (needs pyarrow)")
    ide.add_argument("--scenario", nargs="+", required=True, metavar="S.toml",
                     help="known values (one for all logs, or one per log); the values "
                     "of the fitted parameters are the starting guess")
    ide.add_argument("--fit", required=True, metavar="NAME,...",
                     help="parameters to fit, e.g. wire_modulus,wire_damping")
    ide.add_argument("--input", choices=("capstan", "torque"), default="capstan",
                     help="what drives the model: the logged capstan motion (default) "
                     "or the logged motor torque")
    ide.add_argument("--noise", default=None, metavar="CH=SIGMA,...",
                     help="known noise std per channel (SI units); others estimated")
    ide.add_argument("--starts", type=int, default=1,
                     help="number of starts (multi-start)")
    ide.add_argument("--smoothing", type=float, default=None,
                     help="smoothing spline lambda (s^3) of the input; default GCV")
    ide.add_argument("--input-correction", type=float, default=0.5, metavar="SECONDS",
                     help="knot spacing of the fitted input correction; 0 for none")
    ide.add_argument("--window", type=float, default=WINDOW, metavar="SECONDS",
                     help="length of the windows a long log (at least 3 windows long) "
                     "is cut into, each fitted with its own start state and input "
                     "correction; 0 fits every log whole (default: %(default)s s, as "
                     "identify's window)")
    ide.add_argument("--columns", default=None,
                     help="the logger's column names: logger_name=model_name,... "
                     "(CSV header, .mat variable or Parquet column names)")
    ide.add_argument("--out", default=os.path.join("results", "identify"))
    ide.set_defaults(func=_cmd_identify)

    for module in (_tune_cli, _sweep_cli, _export_cli, _drive_cli, crane_cli):
        module.add_parser(sub)
    return parser


def _global_options(parser) -> None:
    parser.add_argument("--version", action="version",
                        version=f"difffun {__version__}")
    parser.add_argument("-q", "--quiet", action="store_true",
                        help="print nothing on stdout (errors and warnings still go "
                        "to stderr)")
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an unexpected error")
    parser.add_argument("--no-cache", action="store_true",
                        help="do not use JAX's persistent compilation cache nor the "
                        "kept compiled runs (also: DIFFFUN_NO_CACHE=1; "
                        "DIFFFUN_NO_PROGRAMS=1 turns off the kept runs alone)")
    parser.add_argument("--cache-dir", default=None, metavar="DIR",
                        help="the compilation cache folder (also: DIFFFUN_CACHE_DIR; "
                        "default: $XDG_CACHE_HOME/difffun/jax or ~/.cache/difffun/jax)")


def _enable_cache(args) -> None:
    """JAX's persistent compilation cache, so a repeated command does not recompile.
    The CLI turns it on; the library leaves global configuration to the caller (one
    line: ``jax.config.update("jax_compilation_cache_dir", DIR)``)."""
    if args.no_cache or os.environ.get("DIFFFUN_NO_CACHE", "") not in ("", "0"):
        return
    folder = args.cache_dir or os.environ.get("DIFFFUN_CACHE_DIR")
    if not folder:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(
            os.path.expanduser("~"), ".cache")
        folder = os.path.join(base, "difffun", "jax")
    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    # Beside it, the compiled runs themselves (no tracing on a warm start), unless
    # DIFFFUN_NO_PROGRAMS=1 (JAX's cache alone).
    if os.environ.get("DIFFFUN_NO_PROGRAMS", "") in ("", "0"):
        programs.use_folder(os.path.join(folder, "programs"))


def _warning_text(w: Warning) -> str:
    """A warning of difffun's as the CLI prints it: its first line, without a leading
    ``difffun: `` (the CLI adds its own)."""
    return one_line(w).removeprefix("difffun: ")


@contextlib.contextmanager
def _one_line_warnings():
    """Print difffun's own warnings as the CLI prints its errors: one line on stderr,
    ``difffun: warning: ...``, without Python's file and source line. Other
    warnings keep Python's format; the filters (``-W``, ``PYTHONWARNINGS``) still
    decide which are shown. (The warnings of ``import difffun`` itself come before
    this and keep Python's format.)"""
    shown = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if not issubclass(category, DifffunWarning):
            return shown(message, category, filename, lineno, file, line)
        text = _warning_text(message if isinstance(message, Warning)
                             else category(message))
        try:
            print(f"difffun: warning: {text}",
                  file=sys.stderr if file is None else file)
        except OSError:  # stderr gone: dropped, as Python's own handler does
            pass

    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = shown


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``difffun`` command; returns the exit code.

    0: done; 1: done with a result that needs attention (e.g. a fit that did not
    converge), a warning of difffun's made an error (``-W error``), or an unexpected
    internal error (one line; ``--debug`` for the traceback); 2: bad input, nothing
    written; 130: interrupted.
    """
    args = None
    try:
        parser = _build_parser()
        args = parser.parse_args(argv)
        if getattr(args, "func", None) is None:
            parser.print_help()
            return 2
        _enable_cache(args)
        with _one_line_warnings():
            if args.quiet:
                with contextlib.redirect_stdout(io.StringIO()):
                    return int(args.func(args) or 0)
            return int(args.func(args) or 0)
    except _UsageError as e:
        print(str(e), file=sys.stderr)
        return 2
    except (DifffunError, OSError) as e:
        print(f"difffun: error: {one_line(e)}", file=sys.stderr)
        return 2
    except RuntimeError as e:  # equinox runtime errors raised under jit
        if not is_check_failure(e):
            return _internal(e, args)
        print(f"difffun: error: {one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("difffun: interrupted", file=sys.stderr)
        return 130
    except DifffunWarning as e:  # a warning made an error (-W error): stops the command
        print(f"difffun: error: {_warning_text(e)} (a warning, made an error by -W or "
              "PYTHONWARNINGS)", file=sys.stderr)
        return 1
    except Exception as e:  # noqa: BLE001 - anything else: one line, exit 1
        return _internal(e, args)


def _internal(e: BaseException, args) -> int:
    if args is not None and getattr(args, "debug", False):
        raise e
    print(f"difffun: internal error: {type(e).__name__}: {one_line(e)} (run with "
          "--debug for the traceback, and please report it)", file=sys.stderr)
    return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
