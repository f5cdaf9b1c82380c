"""Scenarios: parameters + initial speed + law + what the law is imposed on; TOML I/O."""

from __future__ import annotations

import math
import os
import tomllib

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ._errors import DifffunInputError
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

#: TOML law kinds: kind -> (class, {parameter: (unit, default)}). A default of None
#: means the key is required (for ``input_shaped``: unless ``span`` is given).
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


def _coefficients(where: str, key: str, value, ndim: int) -> list:
    """A TOML array of numbers (ndim 1) or of [cosine, sine] pairs (ndim 2)."""
    shape = "an array of numbers" if ndim == 1 else "an array of [cosine, sine] pairs"
    bad = DifffunInputError(f"[{where}] {key} must be {shape}; got {value!r}")
    if not isinstance(value, list | tuple) or len(value) == 0:
        raise bad
    if ndim == 2:
        if not all(isinstance(row, list | tuple) and len(row) == 2 for row in value):
            raise bad
        return [[_number(where, key, x, "-") for x in row] for row in value]
    return [_number(where, key, x, "-") for x in value]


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
    if shaper not in ("ZV", "ZVD", "EI"):
        raise DifffunInputError(
            f"[{where}] shaper must be \"ZV\", \"ZVD\" or \"EI\"; got {shaper!r}"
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
        if isinstance(span, bool) or span not in (1, 2):
            raise DifffunInputError(f"[{where}] span must be 1 or 2; got {span!r}")
        vary = table.get("vary", True)
        if not isinstance(vary, bool):
            raise DifffunInputError(
                f"[{where}] vary must be true or false; got {vary!r}"
            )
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
    table = dict(table)
    kind = table.pop("kind", "constant_deceleration")
    if kind not in LAW_KINDS:
        raise DifffunInputError(
            f"unknown [{where}] kind {kind!r}; use one of {', '.join(LAW_KINDS)}"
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
    table = dict(table)
    on = table.pop("on", "car1")
    if on not in _TARGETS:
        raise DifffunInputError(
            f"unknown [law] on = {on!r}; use one of {', '.join(_TARGETS)}"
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


def _plant_options(doc: dict) -> dict:
    """The plant options of issue 7 from the ``[track]``, ``[wires]`` and ``[gearbox]``
    tables (see parse_scenario)."""
    from ._drivetrain import Gearbox
    from ._track import TrackProfile

    out = {}
    track = doc.get("track")
    if track is not None:
        _unknown("track", track, ("chainage", "slope_angle"))
        for key in ("chainage", "slope_angle"):
            if key not in track:
                raise DifffunInputError(
                    f"[track] needs {key} ({'m' if key == 'chainage' else 'rad'}): a list "
                    "of numbers, one per point of the profile"
                )
        d = _coefficients("track", "chainage", track["chainage"], 1)
        a = _coefficients("track", "slope_angle", track["slope_angle"], 1)
        out["track"] = TrackProfile(d, a)
    wires = doc.get("wires")
    if wires is not None:
        _unknown("wires", wires, ("tension_only", "slack_force_scale"))
        if "tension_only" in wires:
            if not isinstance(wires["tension_only"], bool):
                raise DifffunInputError("[wires] tension_only must be true or false")
            out["tension_only"] = wires["tension_only"]
        if "slack_force_scale" in wires:
            out["slack_force_scale"] = _positive(
                "wires", "slack_force_scale", wires["slack_force_scale"], "N"
            )
    gearbox = doc.get("gearbox")
    if gearbox is not None:
        units = {"ratio": "-", "efficiency": "-", "motor_inertia": "kg m^2",
                 "gear_inertia": "kg m^2", "wheel_inertia": "kg m^2"}
        _unknown("gearbox", gearbox, tuple(units))
        out["gearbox"] = Gearbox(
            **{k: _number("gearbox", k, v, units[k]) for k, v in gearbox.items()}
        )
    return out


def parse_scenario(doc: dict, *, source: str = "scenario") -> Scenario:
    """A :class:`Scenario` from a parsed TOML document.

    Tables: ``case`` (optional top-level key, ``"A"``/``"B"``/``"C"``: start from that
    paper case instead of the plain preset), ``[params]`` (any subset of the
    :class:`~difffun.FunicularParams` names, SI units), ``[initial] speed`` (m/s),
    ``[law]`` (see :func:`law_from_table`), ``[run] duration`` (s) and optionally
    ``rtol``, ``atol``, ``max_steps``. Plant options (issue 7): ``[track] chainage``
    (m from the top station) and ``slope_angle`` (rad) lists, ``[wires] tension_only``
    and ``slack_force_scale`` (N), ``[gearbox] ratio, efficiency, motor_inertia,
    gear_inertia, wheel_inertia`` (kg m²).
    """
    _unknown(source, doc, ("case", "params", "initial", "law", "run", "track", "wires", "gearbox"))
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
    params = params.replace(**_plant_options(doc))
    initial = doc.get("initial", {})
    _unknown("initial", initial, ("speed",))
    if "speed" in initial:
        v0 = _number("initial", "speed", initial["speed"], "m/s")
    params = params.validate()  # eager, clear errors before anything runs
    law, on = law_from_table(doc.get("law", {}), params=params)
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
