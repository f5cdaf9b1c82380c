"""Scenarios: parameters + initial speed + law + what the law is imposed on; TOML I/O."""

from __future__ import annotations

import dataclasses
import difflib
import inspect
import json
import math
import os
import tomllib

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ._engine.closed_loop import EnergyShapingStop, SpeedPI
from ._engine.drives import AbstractDrive, CapstanKinematics, Planner
from ._engine.simulate import planner_algebraic, simulate
from ._engine.solve import MAX_SAVED_SAMPLES, SolverOptions, check_saved_samples
from ._errors import DifffunInputError, did_you_mean
from ._laws import (
    AbstractMotionLaw,
    ConstantDeceleration,
    Cycloidal,
    FourierDeceleration,
    FreeFormDeceleration,
    FreeFormStop,
    InputShaped,
    Polynomial345,
    Polynomial4567,
    SCurve,
)
from ._plant.drivetrain import Gearbox, GearMesh
from ._plant.params import (
    CASES,
    PARAM_UNITS,
    FunicularParams,
    check_friction_model,
    check_names,
    paper,
    paper_case,
)
from ._plant.track import TrackProfile

__all__ = [
    "Scenario",
    "load_scenario",
    "parse_scenario",
    "read_toml",
    "DriveSetup",
    "parse_drive_tables",
    "DRIVE_CONTROLLERS",
    "LAW_KINDS",
    "law_from_table",
    "law_to_table",
    "law_to_toml",
    "paper_scenario",
]

LAW_KINDS: dict[str, tuple[type, dict[str, tuple[str, object]]]] = {
    "constant_deceleration": (ConstantDeceleration, {"deceleration": ("m/s^2", 0.25)}),
    "cycloidal": (Cycloidal, {"duration": ("s", 12.0)}),
    "polynomial_345": (Polynomial345, {"duration": ("s", 12.0)}),
    "polynomial_4567": (Polynomial4567, {"duration": ("s", 12.0)}),
    "s_curve": (
        SCurve,
        {"max_deceleration": ("m/s^2", 0.25), "max_jerk": ("m/s^3", 0.1)},
    ),
    "free_form": (
        FreeFormDeceleration,
        {
            "coefficients": ("-, N numbers", (0.0, 0.0, 0.0, 0.0)),
            "duration": ("s", 12.0),
        },
    ),
    "free_form_stop": (
        FreeFormStop,
        {
            "coefficients": ("-, N numbers", (0.0, 0.0, 0.0, 0.0)),
            "distance": ("m", 18.0),
        },
    ),
    "fourier": (
        FourierDeceleration,
        {
            "coefficients": ("-, N [cosine, sine] pairs", ((1.0, 0.0),)),
            "duration": ("s", 12.0),
        },
    ),
    "input_shaped": (
        InputShaped,
        {
            "base": ("inline law table, no 'on'", {"kind": "constant_deceleration"}),
            "shaper": ("ZV, ZVD or EI", "ZV"),
            "tolerance": ("-", 0.05),
            "span": ("1 or 2, from the scenario's params", None),
            "vary": ("true or false, with span", True),
            "stiffness_length": ("N", None),
            "length": ("m", None),
            "mass": ("kg", None),
            "mass_per_length": ("kg/m", 0.0),
            "damping": ("N s/m", 0.0),
            "direction": ("-1, 0 or +1", 0.0),
        },
    ),
}
"""TOML law kinds: kind → (class, {parameter: (unit, default)}); a default of None
means the key is required."""
# input_shaped keys that describe the span explicitly (the alternative to span).
_SPAN_KEYS = (
    "stiffness_length",
    "length",
    "mass",
    "mass_per_length",
    "damping",
    "direction",
)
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

    def drive(self, algebraic: bool | None = None) -> AbstractDrive:
        """The drive this scenario runs: :class:`~difffun.CapstanKinematics` of the law
        for ``on="capstan"``, else the :class:`~difffun.Planner` imposing it on the car
        (``algebraic`` as for :func:`~difffun.plan`). The one place that maps ``on`` to
        a drive (``run``, ``tune`` and ``sweep`` go through it)."""
        if self.on == "capstan":
            return CapstanKinematics(self.law)
        if algebraic is None:
            algebraic = planner_algebraic(self.params.wire_damping)
        return Planner(self.law, car=int(self.on[-1]), algebraic=bool(algebraic))

    def run(self, *, algebraic: bool | None = None, **kwargs):
        """Simulate this scenario's :meth:`drive` (``on="capstan"``: prescribed capstan
        kinematics; ``"car1"``/``"car2"``: the paper's planner).

        Keyword arguments go to :func:`~difffun.simulate`.
        """
        kwargs.setdefault("duration", self.duration)
        kwargs.setdefault("options", self.options)
        return simulate(self.params, self.initial_speed, self.drive(algebraic), **kwargs)


def paper_scenario(case: str) -> Scenario:
    """The paper's case A, B or C: 0.25 m/s² imposed on car 1, 24 s."""
    params, v0 = paper_case(case)
    return Scenario(params, v0, ConstantDeceleration(0.25), on="car1", duration=24.0)


# ------------------------------------------------------------------------------------
# Reading TOML values: every value is checked for its type here, so that a malformed
# file gives one DifffunInputError naming the field, the expected type and unit, and
# the fix (never a TypeError from deep inside).


def _toml(value) -> str:
    """A value as it is written in TOML, for messages (shortened)."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, str):
        text = json.dumps(value)
    elif isinstance(value, dict):
        text = "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}"
    elif isinstance(value, list | tuple):
        text = "[" + ", ".join(_toml(v) for v in value) + "]"
    elif isinstance(value, float):
        text = repr(value)
    else:
        text = str(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _kind_of(value) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list | tuple):
        return "an array"
    if isinstance(value, int | float):
        return "a number"
    return f"a TOML {type(value).__name__}"


def _number(table: str, key: str, value, unit: str) -> float:
    """A finite number (an integer or a float; not a boolean, string or array)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        fix = {
            "a string": ": remove the quotes",
            "an array": ": give one value, not an array",
            "a boolean": "",
        }.get(_kind_of(value), "")
        raise DifffunInputError(
            f"[{table}] {key} must be a number in {unit}; got {_toml(value)} "
            f"({_kind_of(value)}){fix}"
        )
    value = _finite_float(value)
    if value is None:
        raise DifffunInputError(f"[{table}] {key} is NaN or infinite; give a value in {unit}")
    return value


def _finite_float(value) -> float | None:
    """``float(value)``, or None if it is NaN, infinite or too large for a float (TOML
    integers have any size)."""
    try:
        x = float(value)
    except OverflowError:
        return None
    return x if math.isfinite(x) else None


def _integer(table: str, key: str, value, what: str) -> int:
    """A whole number >= 1 (``1e5`` is accepted as 100000; ``1.5`` and ``true`` not)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DifffunInputError(
            f"[{table}] {key} must be a positive integer ({what}); got {_toml(value)} "
            f"({_kind_of(value)})"
        )
    if isinstance(value, float) and not (math.isfinite(value) and value.is_integer()):
        raise DifffunInputError(
            f"[{table}] {key} must be a positive integer ({what}); got {_toml(value)}, "
            "which is not a whole number"
        )
    if value < 1:
        raise DifffunInputError(
            f"[{table}] {key} must be a positive integer ({what}); got {_toml(value)}"
        )
    return int(value)


def _flag(table: str, key: str, value) -> bool:
    if not isinstance(value, bool):
        raise DifffunInputError(
            f"[{table}] {key} must be true or false; got {_toml(value)} "
            f"({_kind_of(value)})"
        )
    return value


def _unknown(table: str, got, allowed, *, elsewhere: dict | None = None) -> None:
    """Refuse keys of ``got`` not in ``allowed``, with a "did you mean"."""

    for key in got:
        if key in allowed:
            continue
        close = difflib.get_close_matches(str(key), [str(a) for a in allowed], n=1)
        if close:
            hint = f"; did you mean {close[0]!r}?"
        elif elsewhere and key in elsewhere:
            hint = f"; it belongs in [{elsewhere[key]}]."
        else:
            hint = ";"
        if table.startswith("top level of "):
            what, where = "table or key", f"at the {table}"
        else:
            what, where = "key", f"in [{table}]"
        raise DifffunInputError(
            f"unknown {what} {key!r} {where}{hint} Allowed: {', '.join(allowed)}"
        )


def _section(doc: dict, name: str, example: str, fix: str = "") -> dict:
    """Table ``name`` of ``doc`` (empty if absent); anything else is refused."""
    value = doc.get(name, {})
    if isinstance(value, dict):
        return value
    raise DifffunInputError(
        f"{name} must be a table, written [{name}] on its own line with "
        f"key = value lines under it (e.g. {example}); got {name} = {_toml(value)} "
        f"({_kind_of(value)}){fix}"
    )


def _coefficients(where: str, key: str, value, ndim: int, unit: str = "-") -> list:
    """A TOML array of numbers (ndim 1) or of [cosine, sine] pairs (ndim 2)."""
    shape = "an array of numbers" if ndim == 1 else "an array of [cosine, sine] pairs"
    example = "[0.0, 1.5, 2.0]" if ndim == 1 else "[[1.0, 0.0], [0.2, -0.1]]"
    bad = DifffunInputError(
        f"[{where}] {key} must be {shape} ({unit}), e.g. {key} = {example}; got "
        f"{_toml(value)}"
    )
    if not isinstance(value, list | tuple) or len(value) == 0:
        raise bad
    if ndim == 2:
        if not all(isinstance(row, list | tuple) and len(row) == 2 for row in value):
            raise bad
        flat = [(f"{key}[{i}][{j}]", x) for i, row in enumerate(value)
                for j, x in enumerate(row)]
    else:
        flat = [(f"{key}[{i}]", x) for i, x in enumerate(value)]
    for name, x in flat:
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise DifffunInputError(
                f"[{where}] {name} must be a number ({unit}); got {_toml(x)} "
                f"({_kind_of(x)}) in {key} = {_toml(value)}"
            )
        if _finite_float(x) is None:
            raise DifffunInputError(
                f"[{where}] {name} is NaN, infinite or too large for a float"
            )
    if ndim == 2:
        return [[float(x) for x in row] for row in value]
    return [float(x) for x in value]


def _positive(where: str, key: str, value, unit: str) -> float:
    v = _number(where, key, value, unit)
    if v <= 0:
        raise DifffunInputError(f"[{where}] {key} must be > 0 {unit}; got {v}")
    return v


def _input_shaped(table: dict, where: str, params) -> InputShaped:
    _, fields = LAW_KINDS["input_shaped"]
    base_table = table.get("base", fields["base"][1])
    if not isinstance(base_table, dict):
        raise DifffunInputError(
            f"[{where}] base must be an inline table such as "
            "base = {kind = \"constant_deceleration\", deceleration = 0.25}"
        )
    if "on" in base_table:
        raise DifffunInputError(
            f"[{where}.base] takes no 'on': the shaped law goes where [{where}] says"
        )
    base = _law(base_table, f"{where}.base", params)
    shaper = table.get("shaper", "ZV")
    if not isinstance(shaper, str) or shaper not in ("ZV", "ZVD", "EI"):
        raise DifffunInputError(
            f"[{where}] shaper must be \"ZV\", \"ZVD\" or \"EI\"; got {_toml(shaper)}"
        )
    tolerance = _number(where, "tolerance", table.get("tolerance", 0.05), "-")
    if not 0 <= tolerance < 1:
        raise DifffunInputError(
            f"[{where}] tolerance must be in [0, 1); got {tolerance}"
        )
    explicit = [k for k in _SPAN_KEYS if k in table]
    if "span" in table:
        if explicit:
            raise DifffunInputError(
                f"[{where}] give either span or the explicit {', '.join(_SPAN_KEYS)}, "
                f"not both (got span and {', '.join(explicit)})"
            )
        span = table["span"]
        number = isinstance(span, int | float) and not isinstance(span, bool)
        if not number or span not in (1, 2):
            raise DifffunInputError(f"[{where}] span must be 1 or 2; got {_toml(span)}")
        vary = _flag(where, "vary", table.get("vary", True))
        if params is None:
            raise DifffunInputError(
                f"[{where}] span = {span} needs the scenario's params: load the whole "
                "scenario (parse_scenario) or pass params=, or give stiffness_length "
                "(N), length (m) and mass (kg) instead"
            )
        return InputShaped.for_span(
            base, params, int(span), shaper, vary=vary, tolerance=tolerance
        )
    if "vary" in table:
        raise DifffunInputError(
            f"[{where}] vary goes with span; without span use direction = 0"
        )
    missing = [k for k in ("stiffness_length", "length", "mass") if k not in table]
    if missing:
        raise DifffunInputError(
            f"[{where}] input_shaped needs span = 1 or 2, or {', '.join(missing)}"
        )
    values = {
        k: _positive(where, k, table[k], fields[k][0])
        for k in ("stiffness_length", "length", "mass")
    }
    for k in ("mass_per_length", "damping"):
        v = _number(where, k, table.get(k, 0.0), fields[k][0])
        if v < 0:
            raise DifffunInputError(
                f"[{where}] {k} must be >= 0 {fields[k][0]}; got {v}"
            )
        values[k] = v
    direction = _number(where, "direction", table.get("direction", 0.0), "-")
    if direction not in (-1.0, 0.0, 1.0):
        raise DifffunInputError(
            f"[{where}] direction must be -1, 0 or 1; got {direction}"
        )
    return InputShaped(base, shaper, direction=direction, tolerance=tolerance, **values)


def _law(table: dict, where: str, params) -> AbstractMotionLaw:
    """A law from a table without ``on`` (``where`` names the table in messages)."""
    if not isinstance(table, dict):
        raise DifffunInputError(
            f"[{where}] must be a table such as {{kind = \"cycloidal\", duration = "
            f"12.0}}; got {_toml(table)} ({_kind_of(table)})"
        )
    table = dict(table)
    kind = table.pop("kind", "constant_deceleration")
    if not isinstance(kind, str) or kind not in LAW_KINDS:

        hint = did_you_mean(kind, LAW_KINDS, "did you mean {!r}? ")
        raise DifffunInputError(
            f"unknown [{where}] kind {kind!r} ({_kind_of(kind)}); {hint}use one of "
            f"{', '.join(LAW_KINDS)} (a string)"
        )
    cls, fields = LAW_KINDS[kind]
    _unknown(where, table, ("kind", *fields))
    if cls is InputShaped:
        return _input_shaped(table, where, params)
    values = {}
    for name, (unit, default) in fields.items():
        value = table.get(name, default)
        if name == "coefficients":
            ndim = 2 if cls is FourierDeceleration else 1
            values[name] = _coefficients(where, name, value, ndim)
        else:
            values[name] = _positive(where, name, value, unit)
    if cls is FourierDeceleration and not sum(c for c, _ in values["coefficients"]) > 0:
        raise DifffunInputError(
            f"[{where}] the cosine coefficients (first of each pair) must sum to > 0"
        )
    return cls(**values)


def law_from_table(
    table: dict, *, params: FunicularParams | None = None
) -> tuple[AbstractMotionLaw, str]:
    """A law and its target from a TOML ``[law]`` table.

    ``kind`` is one of :data:`LAW_KINDS`; ``on`` is ``capstan``, ``car1`` (default) or
    ``car2``; the other keys are the law's parameters in SI units (defaults: the
    paper's 0.25 m/s², 12 s stops). Coefficients are TOML arrays: ``free_form`` takes
    ``coefficients = [c1, c2, ...]``, ``fourier`` one ``[cosine, sine]`` pair per
    harmonic, ``coefficients = [[1.0, 0.0], [0.2, -0.1]]``.

    ``input_shaped`` takes the law it shapes as an inline table without ``on``,
    ``base = {kind = "constant_deceleration", deceleration = 0.25}``, a ``shaper``
    (``"ZV"``, ``"ZVD"`` or ``"EI"``, with ``tolerance`` V for EI), and the span either
    as ``span = 1`` or ``2`` (built from ``params`` by
    :meth:`~difffun.InputShaped.for_span`; ``vary = false`` for the fixed-frequency
    shaper) or explicitly as ``stiffness_length`` (N), ``length`` (m), ``mass`` (kg),
    ``mass_per_length`` (kg/m), ``damping`` (N s/m) and ``direction`` (-1, 0, 1), the
    form :func:`law_to_table` writes.

    Args:
        table: the parsed table.
        params: the scenario's parameters, needed only by ``input_shaped`` with
            ``span`` (:func:`parse_scenario` passes them).

    Raises:
        DifffunInputError: unknown kind, target or key; a bad value.
    """
    if not isinstance(table, dict):
        raise DifffunInputError(
            "law must be a table, written [law] on its own line with key = value lines "
            "under it (e.g. [law] kind = \"cycloidal\" and duration = 12.0); got law = "
            f"{_toml(table)} ({_kind_of(table)})"
            + (
                f": write [law] then kind = {_toml(table)}"
                if isinstance(table, str) and table in LAW_KINDS
                else ""
            )
        )
    table = dict(table)
    on = table.pop("on", "car1")
    if not isinstance(on, str) or on not in _TARGETS:
        raise DifffunInputError(
            f"unknown [law] on = {_toml(on)}; use one of {', '.join(_TARGETS)} "
            "(a string)"
        )
    return _law(table, "law", params), on


def _law_fields(law: AbstractMotionLaw) -> dict:
    for kind, (cls, fields) in LAW_KINDS.items():
        if type(law) is not cls:
            continue
        table: dict = {"kind": kind}
        if cls is InputShaped:
            table["base"] = _law_fields(law.base)
            table["shaper"] = law.shaper
            table["tolerance"] = float(law.tolerance)
            for name in _SPAN_KEYS[:-1]:
                table[name] = float(getattr(law, name))
            table["direction"] = int(round(float(law.direction)))
            return table
        for name in fields:
            value = np.asarray(getattr(law, name))
            table[name] = value.tolist() if value.ndim else float(value)
        return table
    raise DifffunInputError(f"{type(law).__name__} has no TOML form")


def law_to_table(law: AbstractMotionLaw, on: str) -> dict:
    """The TOML ``[law]`` table of a law (inverse of :func:`law_from_table`).

    Every kind is written with explicit values (an ``input_shaped`` law with its span
    as numbers, not as ``span = ...``), so reading the table back needs no params.
    """
    fields = _law_fields(law)
    return {"kind": fields.pop("kind"), "on": on, **fields}


def _toml_value(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v))


def law_to_toml(law: AbstractMotionLaw, on: str, *, case: str | None = None,
                comment: str = "") -> str:
    """A scenario file holding ``law`` (``[law]``, :func:`law_to_table`) and
    optionally ``case``: ``difffun simulate`` runs it and :func:`load_scenario` reads
    it back to the same law (floats written with all their digits)."""
    lines = [f"# {comment}", ""] if comment else []
    if case is not None:
        lines += [f"case = {_toml_value(case)}", ""]
    lines.append("[law]")
    lines += [f"{k} = {_toml_value(v)}" for k, v in law_to_table(law, on).items()]
    return "\n".join(lines) + "\n"


#: The scenario file's simple tables: key -> (kind, unit or meaning). Kinds: "number",
#: "positive" (> 0), "integer" (>= 1), "flag" (true/false) and "numbers" (an array).
#: [params] takes every FunicularParams field as a number; [law] has its own schema,
#: LAW_KINDS.
_TABLES: dict[str, dict[str, tuple[str, str]]] = {
    "initial": {"speed": ("number", "m/s")},
    "run": {
        "duration": ("positive", "s"),
        "rtol": ("positive", "-"),
        "atol": ("positive", "SI units of the state"),
        "max_steps": ("integer", "solver steps"),
    },
    "track": {"chainage": ("numbers", "m"), "slope_angle": ("numbers", "rad")},
    "wires": {"tension_only": ("flag", "-"), "slack_force_scale": ("positive", "N")},
    "gearbox": {
        "ratio": ("number", "-"),
        "efficiency": ("number", "-"),
        "motor_inertia": ("number", "kg m^2"),
        "gear_inertia": ("number", "kg m^2"),
        "wheel_inertia": ("number", "kg m^2"),
    },
}
_EXAMPLES = {
    "params": "[params] car_mass = 12000.0",
    "initial": "[initial] speed = 3.0",
    "law": "[law] kind = \"cycloidal\"",
    "run": "[run] duration = 24.0",
    "track": "[track] chainage = [0.0, 1400.0] and slope_angle = [0.12, 0.12]",
    "wires": "[wires] tension_only = true",
    "gearbox": "[gearbox] ratio = 30.0",
}
_TOP_KEYS = ("case", "params", "initial", "law", "run", "track", "wires", "gearbox")


def _read_table(doc: dict, name: str) -> dict | None:
    """Table ``name`` of ``doc`` checked against :data:`_TABLES` (None if absent)."""
    if name not in doc:
        return None
    table = _section(doc, name, _EXAMPLES[name])
    schema = _TABLES[name]
    _unknown(name, table, tuple(schema))
    out = {}
    for key, value in table.items():
        kind, unit = schema[key]
        if kind == "number":
            out[key] = _number(name, key, value, unit)
        elif kind == "positive":
            out[key] = _positive(name, key, value, unit)
        elif kind == "integer":
            out[key] = _integer(name, key, value, unit)
        elif kind == "flag":
            out[key] = _flag(name, key, value)
        else:
            out[key] = _coefficients(name, key, value, 1, unit)
    return out


def _plant_options(doc: dict) -> dict:
    """The plant options of issue 7 from the ``[track]``, ``[wires]`` and ``[gearbox]``
    tables (see parse_scenario)."""

    out = {}
    track = _read_table(doc, "track")
    if track is not None:
        for key in ("chainage", "slope_angle"):
            if key not in track:
                raise DifffunInputError(
                    f"[track] needs {key} ({'m' if key == 'chainage' else 'rad'}): a list "
                    "of numbers, one per point of the profile"
                )
        out["track"] = TrackProfile(track["chainage"], track["slope_angle"])
    wires = _read_table(doc, "wires")
    if wires is not None:
        out.update(wires)
    gearbox = _read_table(doc, "gearbox")
    if gearbox is not None:
        out["gearbox"] = Gearbox(**gearbox)
    return out


def _friction_options(ptable: dict) -> dict:
    """Pop ``friction_model`` (a string) and ``static_friction`` (-) from a
    ``[params]`` table: the friction plant options (issue 14)."""
    out = {}
    if "friction_model" in ptable:
        model_name = ptable.pop("friction_model")
        check_friction_model(model_name, "[params] friction_model")
        out["friction_model"] = model_name
    if "static_friction" in ptable:
        out["static_friction"] = _number(
            "params", "static_friction", ptable.pop("static_friction"), "-"
        )
    return out


def _default_dt_save() -> float:
    """The sample interval of :meth:`Scenario.run` (simulate's default dt_save), s."""


    return float(inspect.signature(simulate).parameters["dt_save"].default)


def parse_scenario(doc: dict, *, source: str = "scenario") -> Scenario:
    """A :class:`Scenario` from a parsed TOML document.

    Tables: ``case`` (optional top-level key, ``"A"``/``"B"``/``"C"``: start from that
    paper case instead of the plain preset), ``[params]`` (any subset of the
    :class:`~difffun.FunicularParams` names, SI units), ``[initial] speed`` (m/s),
    ``[law]`` (see :func:`law_from_table`; ``[params]`` also takes the friction
    options ``friction_model = "tanh" | "stick_slip"`` and ``static_friction`` (-)),
    ``[run] duration`` (s) and optionally
    ``rtol``, ``atol``, ``max_steps``. Plant options (issue 7): ``[track] chainage``
    (m from the top station) and ``slope_angle`` (rad) lists, ``[wires] tension_only``
    and ``slack_force_scale`` (N), ``[gearbox] ratio, efficiency, motor_inertia,
    gear_inertia, wheel_inertia`` (kg m²).

    Every table and value is checked for its type first (:data:`_TABLES`,
    :data:`LAW_KINDS`): a value of the wrong type, an unknown table or key (with the
    closest known name), or a run too long to hold in memory (more than
    :data:`~difffun._solve.MAX_SAVED_SAMPLES` samples at the run's 0.01 s) is a
    :class:`~difffun.DifffunInputError` naming the field.
    """
    if not isinstance(doc, dict):
        raise DifffunInputError(
            f"{source}: a scenario is a TOML document (a table); got {_kind_of(doc)}"
        )
    where = {key: name for name, keys in _TABLES.items() for key in keys}
    where.update({key: "params" for key in (*PARAM_UNITS, "friction_model",
                                             "static_friction")})
    _unknown(f"top level of {source}", doc, _TOP_KEYS, elsewhere=where)
    case = doc.get("case")
    if case is not None:
        if not isinstance(case, str):
            raise DifffunInputError(
                f"case must be \"A\", \"B\" or \"C\" (a string, the paper's case); "
                f"got case = {_toml(case)}"
            )
        params, v0 = paper_case(case)
    else:
        params, v0 = paper(), CASES["A"][2]
    ptable = dict(_section(doc, "params", _EXAMPLES["params"]))
    friction = _friction_options(ptable)
    check_names(ptable, "parameter")
    changes = {k: _number("params", k, v, PARAM_UNITS[k]) for k, v in ptable.items()}
    params = params.replace(**changes, **friction)
    params = params.replace(**_plant_options(doc))
    initial = _read_table(doc, "initial") or {}
    v0 = initial.get("speed", v0)
    params = params.validate(scalar=True)  # eager, clear errors before anything runs
    kind = doc.get("law")
    fix = (
        f": write [law] and under it kind = {_toml(kind)}"
        if isinstance(kind, str) and kind in LAW_KINDS
        else ""
    )
    law, on = law_from_table(_section(doc, "law", _EXAMPLES["law"], fix), params=params)
    run = _read_table(doc, "run") or {}
    duration = run.pop("duration", 24.0)
    dt_save = _default_dt_save()
    n = int(round(duration / dt_save)) + 1
    longest = (MAX_SAVED_SAMPLES - 1) * dt_save
    check_saved_samples(
        n,
        MAX_SAVED_SAMPLES,
        t1=duration,
        field="[run] duration",
        remedy=(
            f"a scenario's run is saved every {dt_save:g} s, so [run] duration can be "
            f"at most {longest:g} s ({longest / 3600:.1f} h); shorten it"
        ),
    )
    return Scenario(
        params, v0, law, on=on, duration=duration, options=SolverOptions(**run)
    )


def read_toml(path, what: str = "scenario") -> dict:
    """Parse a TOML file, every failure a one-line :class:`DifffunInputError` that
    names the file (missing, a directory, unreadable, not UTF-8 text, bad TOML)."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise DifffunInputError(f"{what} file {path!r} not found") from None
    except IsADirectoryError:
        raise DifffunInputError(
            f"{what} file {path!r} is a directory; give the path of a .toml file"
        ) from None
    except PermissionError:
        raise DifffunInputError(
            f"{what} file {path!r} cannot be read (permission denied)"
        ) from None
    except UnicodeDecodeError as e:
        raise DifffunInputError(
            f"{what} file {path!r} is not UTF-8 text (byte "
            f"{e.object[e.start]:#04x} at offset {e.start}): a {what} is a TOML "
            "text file; is this the right file?"
        ) from None
    except tomllib.TOMLDecodeError as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise DifffunInputError(f"{what} file {path!r} is not valid TOML: {msg}") from None
    except OSError as e:
        raise DifffunInputError(
            f"{what} file {path!r} cannot be read: {e.strerror or e}"
        ) from None


def load_scenario(path) -> Scenario:
    """Read a scenario TOML file (see :func:`parse_scenario`).

    Raises:
        DifffunInputError: missing or unreadable file, not UTF-8 text, bad TOML,
            unknown names, values of the wrong type, bad values.
    """
    return parse_scenario(read_toml(path), source=os.path.basename(os.fspath(path)))


# ------------------------------------------------------------------------------------
# The drive tables of a scenario file (``difffun drive``)

#: The controllers of :func:`difffun.run_drive` and their gain fields.
DRIVE_CONTROLLERS = ("ideal", "pi", "energy")
_SHAFTS = ("capstan", "motor")


@dataclasses.dataclass(frozen=True)
class DriveSetup:
    """The drive tables of a scenario file, checked.

    Attributes:
        mesh: the :class:`~difffun.GearMesh` whose forces to report, or None.
        mesh_on: the shaft the mesh sits on, ``"capstan"`` or ``"motor"``.
        breaking_load: the wire's minimum breaking force, N (None: the default).
        max_torque: motor torque limit, N m at the motor shaft (None: the default of
            :func:`difffun.run_drive`).
        max_power: motor power limit, W (None: no limit).
        gains: the controller's gains (field names of SpeedPI / EnergyShapingStop).
    """

    mesh: GearMesh | None = None
    mesh_on: str = "capstan"
    breaking_load: float | None = None
    max_torque: float | None = None
    max_power: float | None = None
    gains: dict = dataclasses.field(default_factory=dict)


_DRIVE_EXAMPLES = {"motor": "[motor] max_torque = 2000.0", "mesh": "[mesh] module = 0.02",
                   "wire": "[wire] breaking_load = 1.1e6",
                   "controller": "[controller] kp = 2e5"}


def check_controller(controller: str) -> None:
    """Refuse a controller name that is not one of :data:`DRIVE_CONTROLLERS`."""
    if controller not in DRIVE_CONTROLLERS:
        raise DifffunInputError(
            f"controller {controller!r} is unknown"
            f"{did_you_mean(controller, DRIVE_CONTROLLERS)}; use one of "
            f"{', '.join(DRIVE_CONTROLLERS)}")


def _drive_table(doc: dict, name: str, allowed) -> dict:
    """Take table ``name`` out of ``doc``, checked as every scenario table is."""
    table = _section(doc, name, _DRIVE_EXAMPLES[name])
    _unknown(name, table, tuple(allowed))
    doc.pop(name, None)
    return dict(table)


def parse_drive_tables(doc: dict, controller: str) -> tuple[dict, DriveSetup]:
    """Split a parsed scenario document into (the scenario's own tables, the checked
    drive tables): ``[motor] max_torque`` (N m), ``max_power`` (W); ``[mesh] module``
    (m), ``teeth``, ``pressure_angle``, ``helix_angle`` (rad), ``shaft``
    (``"capstan"``/``"motor"``); ``[wire] breaking_load`` (N); ``[controller]`` (the
    gains of ``controller``: SpeedPI's fields for ``"pi"``, EnergyShapingStop's for
    ``"energy"``, none for ``"ideal"``)."""
    check_controller(controller)
    doc = dict(doc)
    motor = _drive_table(doc, "motor", ("max_torque", "max_power"))
    mesh_t = _drive_table(doc, "mesh", ("module", "teeth", "pressure_angle",
                                        "helix_angle", "shaft"))
    wire = _drive_table(doc, "wire", ("breaking_load",))
    fields = {
        "pi": [f.name for f in dataclasses.fields(SpeedPI) if f.name != "reference"],
        "energy": [f.name for f in dataclasses.fields(EnergyShapingStop)],
        "ideal": [],
    }[controller]
    ctrl = _drive_table(doc, "controller", tuple(fields))
    shaft = mesh_t.pop("shaft", "capstan")
    if shaft not in _SHAFTS:
        raise DifffunInputError('[mesh] shaft must be "capstan" or "motor"')
    mesh = (GearMesh(**{k: _number("mesh", k, v, "-") for k, v in mesh_t.items()})
            if mesh_t else None)
    setup = DriveSetup(
        mesh=mesh, mesh_on=shaft,
        breaking_load=(_positive("wire", "breaking_load", wire["breaking_load"], "N")
                       if "breaking_load" in wire else None),
        max_torque=(_positive("motor", "max_torque", motor["max_torque"], "N m")
                    if "max_torque" in motor else None),
        max_power=(_positive("motor", "max_power", motor["max_power"], "W")
                   if "max_power" in motor else None),
        gains={k: _number("controller", k, v, "-") for k, v in ctrl.items()},
    )
    return doc, setup
