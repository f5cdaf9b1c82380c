"""Scenarios: parameters + initial speed + law + what the law is imposed on; TOML I/O."""

from __future__ import annotations

import math
import os
import tomllib

import equinox as eqx
import jax.numpy as jnp

from ._errors import DifffunInputError
from ._laws import AbstractMotionLaw, ConstantDeceleration, Cycloidal
from ._params import CASES, FunicularParams, check_names, paper, paper_case
from ._solve import SolverOptions

__all__ = [
    "Scenario",
    "load_scenario",
    "parse_scenario",
    "LAW_KINDS",
    "law_from_table",
    "law_to_table",
    "paper_scenario",
]

#: TOML law kinds: kind -> (class, {parameter: (unit, default)}).
LAW_KINDS: dict[str, tuple[type, dict[str, tuple[str, float]]]] = {
    "constant_deceleration": (ConstantDeceleration, {"deceleration": ("m/s^2", 0.25)}),
    "cycloidal": (Cycloidal, {"duration": ("s", 12.0)}),
}
_TARGETS = ("capstan", "car1", "car2")


class Scenario(eqx.Module):
    """One run: parameters, initial speed (m/s), a law, and the body it is imposed on.

    Attributes:
        params: :class:`~difffun.FunicularParams`.
        initial_speed: v0, m/s.
        law: the motion law.
        on: ``"capstan"`` (prescribed capstan kinematics), ``"car1"`` or ``"car2"``
            (the paper's planner). Static.
        duration: length of the run, s. Static (it fixes the number of samples).
        options: solver options. Static.
    """

    params: FunicularParams
    initial_speed: jnp.ndarray = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float))
    law: AbstractMotionLaw = ConstantDeceleration(0.25)
    on: str = eqx.field(static=True, default="car1")
    duration: float = eqx.field(static=True, default=24.0)
    options: SolverOptions = eqx.field(static=True, default=SolverOptions())

    def __check_init__(self):
        if self.on not in _TARGETS:
            raise DifffunInputError(
                f"law target on={self.on!r} is unknown; use one of {', '.join(_TARGETS)}"
            )

    def run(self, **kwargs):
        """Simulate (``on="capstan"``) or plan (``on="car1"``/``"car2"``) this scenario.

        Keyword arguments go to :func:`~difffun.simulate` / :func:`~difffun.plan`.
        """
        from ._simulate import plan, simulate

        kwargs.setdefault("duration", self.duration)
        kwargs.setdefault("options", self.options)
        if self.on == "capstan":
            return simulate(self.params, self.initial_speed, self.law, **kwargs)
        return plan(
            self.params, self.initial_speed, self.law, car=int(self.on[-1]), **kwargs
        )


def paper_scenario(case: str) -> Scenario:
    """The paper's case A, B or C: 0.25 m/s² imposed on car 1, 24 s."""
    params, v0 = paper_case(case)
    return Scenario(params, v0, ConstantDeceleration(0.25), on="car1", duration=24.0)


def _number(table: str, key: str, value, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DifffunInputError(
            f"[{table}] {key} must be a number in {unit}; got {value!r}"
        )
    value = float(value)
    if not math.isfinite(value):
        raise DifffunInputError(f"[{table}] {key} is NaN or infinite; give a value in {unit}")
    return value


def _unknown(table: str, got, allowed) -> None:
    for key in got:
        if key not in allowed:
            raise DifffunInputError(
                f"unknown key {key!r} in [{table}]; allowed: {', '.join(allowed)}"
            )


def law_from_table(table: dict) -> tuple[AbstractMotionLaw, str]:
    """A law and its target from a TOML ``[law]`` table.

    ``kind`` is one of :data:`LAW_KINDS`; ``on`` is ``capstan``, ``car1`` (default) or
    ``car2``; the other keys are the law's parameters in SI units (defaults: the
    paper's 0.25 m/s² and a 12 s cycloidal stop).
    """
    table = dict(table)
    kind = table.pop("kind", "constant_deceleration")
    on = table.pop("on", "car1")
    if kind not in LAW_KINDS:
        raise DifffunInputError(
            f"unknown [law] kind {kind!r}; use one of {', '.join(LAW_KINDS)}"
        )
    if on not in _TARGETS:
        raise DifffunInputError(
            f"unknown [law] on = {on!r}; use one of {', '.join(_TARGETS)}"
        )
    cls, fields = LAW_KINDS[kind]
    _unknown("law", table, ("kind", "on", *fields))
    values = {}
    for name, (unit, default) in fields.items():
        v = _number("law", name, table.get(name, default), unit)
        if v <= 0:
            raise DifffunInputError(f"[law] {name} must be > 0 {unit}; got {v}")
        values[name] = v
    return cls(**values), on


def law_to_table(law: AbstractMotionLaw, on: str) -> dict:
    """The TOML ``[law]`` table of a law (inverse of :func:`law_from_table`)."""
    for kind, (cls, fields) in LAW_KINDS.items():
        if type(law) is cls:
            table = {"kind": kind, "on": on}
            table.update({name: float(getattr(law, name)) for name in fields})
            return table
    raise DifffunInputError(f"{type(law).__name__} has no TOML form")


def parse_scenario(doc: dict, *, source: str = "scenario") -> Scenario:
    """A :class:`Scenario` from a parsed TOML document.

    Tables: ``case`` (optional top-level key, ``"A"``/``"B"``/``"C"``: start from that
    paper case instead of the plain preset), ``[params]`` (any subset of the
    :class:`~difffun.FunicularParams` names, SI units), ``[initial] speed`` (m/s),
    ``[law]`` (see :func:`law_from_table`), ``[run] duration`` (s) and optionally
    ``rtol``, ``atol``, ``max_steps``.
    """
    _unknown(source, doc, ("case", "params", "initial", "law", "run"))
    case = doc.get("case")
    if case is not None:
        params, v0 = paper_case(str(case))
    else:
        params, v0 = paper(), CASES["A"][2]
    ptable = doc.get("params", {})
    if not isinstance(ptable, dict):
        raise DifffunInputError("[params] must be a table of parameter = value")
    check_names(ptable, "parameter")
    from ._params import PARAM_UNITS

    changes = {k: _number("params", k, v, PARAM_UNITS[k]) for k, v in ptable.items()}
    params = params.replace(**changes)
    initial = doc.get("initial", {})
    _unknown("initial", initial, ("speed",))
    if "speed" in initial:
        v0 = _number("initial", "speed", initial["speed"], "m/s")
    law, on = law_from_table(doc.get("law", {}))
    run = doc.get("run", {})
    _unknown("run", run, ("duration", "rtol", "atol", "max_steps"))
    duration = _number("run", "duration", run.get("duration", 24.0), "s")
    if duration <= 0:
        raise DifffunInputError(f"[run] duration must be > 0 s; got {duration}")
    opts = {}
    for key in ("rtol", "atol"):
        if key in run:
            opts[key] = _number("run", key, run[key], "-")
            if opts[key] <= 0:
                raise DifffunInputError(f"[run] {key} must be > 0")
    if "max_steps" in run:
        if not isinstance(run["max_steps"], int) or run["max_steps"] < 1:
            raise DifffunInputError("[run] max_steps must be a positive integer")
        opts["max_steps"] = run["max_steps"]
    params = params.validate()  # eager, clear errors before anything runs
    return Scenario(params, v0, law, on=on, duration=duration, options=SolverOptions(**opts))


def load_scenario(path) -> Scenario:
    """Read a scenario TOML file (see :func:`parse_scenario`).

    Raises:
        DifffunInputError: missing file, bad TOML, unknown names, bad values.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except FileNotFoundError:
        raise DifffunInputError(f"scenario file {path!r} not found") from None
    except tomllib.TOMLDecodeError as e:
        raise DifffunInputError(f"scenario file {path!r} is not valid TOML: {e}") from None
    return parse_scenario(doc, source=os.path.basename(path))
