"""Funicular parameters, the paper preset and its cases, and input validation."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._errors import DifffunInputError, _is_concrete, check, did_you_mean

__all__ = ["FunicularParams", "PARAM_UNITS", "paper", "paper_case", "CASES", "batch_axes"]


def _f64(x) -> Array:
    return jnp.asarray(x, dtype=jnp.float64)


PARAM_UNITS: dict[str, str] = {
    "car_mass": "kg",
    "passenger_mass": "kg",
    "passengers_1": "passengers",
    "passengers_2": "passengers",
    "wire_mass_per_length": "kg/m",
    "wire_area": "m^2",
    "wire_modulus": "Pa",
    "wire_length_1": "m",
    "wire_length_2": "m",
    "slope_angle": "rad",
    "capstan_radius": "m",
    "capstan_inertia": "kg m^2",
    "rolling_friction": "-",
    "car_damping": "N s/m",
    "wire_damping": "N s/m",
    "gravity": "m/s^2",
    "friction_velocity_scale": "m/s",
}
"""Unit of every :class:`FunicularParams` field (SI; used in docs and error
messages)."""

OPTION_UNITS: dict = {
    "static_friction": "-",
    "slack_force_scale": "N",
    "track": {"chainage": "m", "slope_angle": "rad"},
    "gearbox": {"ratio": "-", "efficiency": "-", "motor_inertia": "kg m^2",
                "gear_inertia": "kg m^2", "wheel_inertia": "kg m^2"},
}
"""Units of the numbers in :meth:`FunicularParams.options_dict` (the others are names
and flags)."""

#: Plant options (issues 7 and 14) that replace() accepts besides the parameters.
PLANT_OPTIONS = (
    "track",
    "gearbox",
    "tension_only",
    "slack_force_scale",
    "friction_model",
    "static_friction",
    "friction_phase",
)

#: The car friction laws (``friction_model``).
FRICTION_MODELS = ("tanh", "stick_slip")


def _optional_f64(x):
    return None if x is None else _f64(x)

# Fields that must be strictly positive, and those that must be >= 0.
_POSITIVE = (
    "car_mass",
    "wire_area",
    "wire_modulus",
    "wire_length_1",
    "wire_length_2",
    "capstan_radius",
    "capstan_inertia",
    "gravity",
    "friction_velocity_scale",
)
_NONNEGATIVE = (
    "passenger_mass",
    "passengers_1",
    "passengers_2",
    "wire_mass_per_length",
    "rolling_friction",
    "car_damping",
    "wire_damping",
)


class FunicularParams(eqx.Module):
    """Physical parameters of a two-car funicular, in SI units (see model.md).

    Every field is a float64 JAX array, so a whole parameter set is a pytree that
    ``jit``, ``vmap`` and ``grad`` work through. A batch of parameter sets is the same
    Module with a leading batch axis on (some of) its fields.

    Attributes:
        car_mass: empty car mass m_car, kg.
        passenger_mass: mass of one passenger m_p, kg.
        passengers_1, passengers_2: passengers in car 1 / car 2 (a real number, so it
            can be swept and differentiated).
        wire_mass_per_length: ρ, kg/m. Each car carries half of its free wire, the
            capstan the other halves.
        wire_area: metallic cross-section A, m².
        wire_modulus: Young's modulus E, Pa.
        wire_length_1, wire_length_2: free wire lengths l01, l02 at t = 0, m.
        slope_angle: track gradient α, rad.
        capstan_radius: R, m.
        capstan_inertia: I_c, kg m².
        rolling_friction: Coulomb rolling-friction coefficient μ.
        car_damping: σc (aerodynamic), N s/m.
        wire_damping: σw (internal wire damping), N s/m.
        gravity: g, m/s².
        friction_velocity_scale: v_ε of the smooth sign tanh(v/v_ε), m/s.

    Plant options (issue 7; defaults give model.md's model exactly):

        track: a :class:`~difffun.TrackProfile` (slope as a function of chainage);
            ``None`` means the constant ``slope_angle``. With a track, ``slope_angle``
            is not used.
        gearbox: a :class:`~difffun.Gearbox` between motor and capstan; its reflected
            inertia adds to the capstan's. ``None``: the torque is the capstan shaft's.
        tension_only: wires that cannot push. The wire force is the smooth positive
            part ½(T + √(T² + ε²)) of model.md's linear tension T (static).
        slack_force_scale: ε of that positive part, N.
        friction_model: the cars' Coulomb friction (static). ``"tanh"`` (default,
            model.md): μ·N·tanh(v/v_ε), smooth. ``"stick_slip"``: μ·N·sign(v) while a
            car slides, and stiction: a car whose speed reaches zero sticks while the
            force needed to hold it is within ``static_friction``·N, and breaks away
            when that is exceeded. ``simulate``/``plan`` locate every transition as
            an event (see docs: the model's friction), so gradients flow through
            the event times.
        static_friction: μ_s of ``"stick_slip"`` (-); ``None`` (default) means the
            same as ``rolling_friction``. Must be ≥ ``rolling_friction``.
        friction_phase: internal, set by the simulation while it integrates a
            stick–slip phase (``None`` otherwise; leave it).

    Construct from the preset with :func:`paper` or :func:`paper_case` and change fields
    with :meth:`replace`; :meth:`validate` checks values (eagerly and under jit).
    """

    car_mass: Float[Array, "..."] = eqx.field(converter=_f64, default=12_000.0)
    passenger_mass: Float[Array, "..."] = eqx.field(converter=_f64, default=70.0)
    passengers_1: Float[Array, "..."] = eqx.field(converter=_f64, default=150.0)
    passengers_2: Float[Array, "..."] = eqx.field(converter=_f64, default=0.0)
    wire_mass_per_length: Float[Array, "..."] = eqx.field(converter=_f64, default=6.0)
    wire_area: Float[Array, "..."] = eqx.field(converter=_f64, default=6.35e-4)
    wire_modulus: Float[Array, "..."] = eqx.field(converter=_f64, default=1.2e11)
    wire_length_1: Float[Array, "..."] = eqx.field(converter=_f64, default=1283.0)
    wire_length_2: Float[Array, "..."] = eqx.field(converter=_f64, default=39.0)
    slope_angle: Float[Array, "..."] = eqx.field(
        converter=_f64, default=math.radians(7.0)
    )
    capstan_radius: Float[Array, "..."] = eqx.field(converter=_f64, default=1.75)
    capstan_inertia: Float[Array, "..."] = eqx.field(converter=_f64, default=1_400.0)
    rolling_friction: Float[Array, "..."] = eqx.field(converter=_f64, default=0.01)
    car_damping: Float[Array, "..."] = eqx.field(converter=_f64, default=500.0)
    wire_damping: Float[Array, "..."] = eqx.field(converter=_f64, default=12_000.0)
    gravity: Float[Array, "..."] = eqx.field(converter=_f64, default=9.81)
    friction_velocity_scale: Float[Array, "..."] = eqx.field(
        converter=_f64, default=0.01
    )
    # Plant options (issue 7). Not in model.md's parameter table, so not in
    # field_names(); they are set with replace() or the scenario's [track], [wires] and
    # [gearbox] tables.
    track: Any = None
    gearbox: Any = None
    tension_only: bool = eqx.field(static=True, default=False)
    slack_force_scale: Float[Array, "..."] = eqx.field(converter=_f64, default=100.0)
    friction_model: str = eqx.field(static=True, default="tanh")
    static_friction: Any = eqx.field(converter=_optional_f64, default=None)
    friction_phase: Any = None

    def __check_init__(self):
        check_friction_model(self.friction_model)

    @property
    def static_friction_coefficient(self):
        """μ_s (-): ``static_friction``, or ``rolling_friction`` when it is None."""
        if self.static_friction is None:
            return self.rolling_friction
        return self.static_friction

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """The parameter names of model.md's table, as used in TOML and JSON files."""
        return tuple(PARAM_UNITS)

    def replace(self, **changes) -> FunicularParams:
        """A copy with some fields changed; unknown names raise a clear error.

        Besides the parameters, the plant options ``track``, ``gearbox``,
        ``tension_only``, ``slack_force_scale``, ``friction_model`` and
        ``static_friction`` can be changed here.
        """
        check_names([n for n in changes if n not in PLANT_OPTIONS], "parameter")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, float]:
        """Plain-float dict of every parameter of :meth:`field_names` (for JSON); needs
        concrete values. The plant options are in :meth:`options_dict`."""
        return {name: float(getattr(self, name)) for name in self.field_names()}

    def options_dict(self) -> dict:
        """The plant options as JSON values, so that a results file says which model
        ran: ``friction_model``, ``static_friction`` (μ_s; None = rolling_friction),
        ``tension_only``, ``slack_force_scale``, and ``track`` / ``gearbox`` as None
        or ``{"kind": class name, field: value or list}``; units in
        :data:`OPTION_UNITS`. Needs concrete values."""

        def module(m):
            if m is None:
                return None
            out = {"kind": type(m).__name__}
            for f in dataclasses.fields(m):
                out[f.name] = np.asarray(getattr(m, f.name), dtype=float).tolist()
            return out

        mu_s = self.static_friction
        return {
            "friction_model": self.friction_model,
            "static_friction": None if mu_s is None else float(mu_s),
            "tension_only": bool(self.tension_only),
            "slack_force_scale": float(self.slack_force_scale),
            "track": module(self.track),
            "gearbox": module(self.gearbox),
        }

    def validate(self, *, scalar: bool = False) -> FunicularParams:
        """Check every value; return the (checked) parameters.

        Raises ``DifffunInputError`` eagerly, or an equinox runtime error with the same
        message under ``jit``/``vmap``. Use the returned object, or under jit the check
        is removed as dead code.

        Args:
            scalar: also require every field to be a scalar, as one scenario needs
                (:meth:`check_scalar`). Inside ``jax.vmap`` a batched field is a
                scalar, so this refuses only what a single run cannot take: a field of
                the wrong shape, or a batched field left out of ``in_axes``. Without
                it (the default) a batch of values is checked elementwise.
        """
        if scalar:
            self.check_scalar()
        # Concrete values are tested with NumPy: the same checks without compiling a
        # small XLA program per operation, which cost about a second at the first
        # eager call of a process (every CLI command). Traced: jnp, error_if.
        concrete = _is_concrete(self)
        xp = np if concrete else jnp

        def arr(x):
            return np.asarray(x) if concrete else x

        fields = {}
        for name in self.field_names():
            value = getattr(self, name)
            v = arr(value)
            unit = PARAM_UNITS[name]
            value = check(
                value,
                ~xp.isfinite(v),
                f"{name} is NaN or infinite; give a finite value in {unit}",
            )
            if name in _POSITIVE:
                value = check(
                    value,
                    v <= 0,
                    f"{name} must be > 0 {unit}; got a value <= 0. Fix the sign or "
                    f"the unit of {name}",
                )
            elif name in _NONNEGATIVE:
                value = check(
                    value,
                    v < 0,
                    f"{name} must be >= 0 {unit}; got a negative value. Fix the sign "
                    f"of {name}",
                )
            fields[name] = value
        if self.track is not None:
            fields["track"] = self.track.validated()
        if self.gearbox is not None:
            fields["gearbox"] = self.gearbox.validated()
        fields["slack_force_scale"] = check(
            self.slack_force_scale,
            ~(arr(self.slack_force_scale) > 0),
            "slack_force_scale must be > 0 N (the smoothing of the tension-only wire "
            "law); 100 N is the default",
        )
        if self.static_friction is not None:
            mus = self.static_friction
            fields["static_friction"] = check(
                mus,
                ~xp.isfinite(arr(mus)) | (arr(mus) < arr(fields["rolling_friction"])),
                "static_friction (-) must be finite and >= rolling_friction (a car "
                "that stuck would otherwise break away at once and stop again); leave "
                "it out to use rolling_friction",
            )
        if self.friction_model == "stick_slip":
            fields["rolling_friction"] = check(
                fields["rolling_friction"],
                ~(arr(self.static_friction_coefficient) > 0),
                "friction_model = 'stick_slip' needs static_friction (or, without it, "
                "rolling_friction) > 0 (-): with no stiction a car cannot stick; use "
                "friction_model = 'tanh' for a frictionless track",
            )
        if self.friction_model == "stick_slip" and self.tension_only:
            raise DifffunInputError(
                "friction_model = 'stick_slip' with tension-only wires is not "
                "supported yet; use friction_model = 'tanh' or linear wires "
                "(tension_only = false)"
            )
        slope = fields["slope_angle"]
        fields["slope_angle"] = check(
            slope,
            xp.abs(arr(slope)) >= np.pi / 2,
            "slope_angle must be between -pi/2 and pi/2 rad (it is in radians, not "
            "degrees: 7 degrees is 0.12217 rad)",
        )
        return dataclasses.replace(self, **fields)

    def check_scalar(self) -> None:
        """Raise :class:`~difffun.DifffunInputError` unless every field is a scalar.

        One simulation takes one value per field. A batch is the same Module with a
        leading axis on some fields, mapped with ``jax.vmap`` and
        :func:`~difffun.batch_axes`, inside which each batched field is a scalar
        again. Shapes are static, so this works eagerly and under every transform.
        """
        for name in (*self.field_names(), "slack_force_scale"):
            shape = jnp.shape(getattr(self, name))
            if shape != ():
                unit = PARAM_UNITS.get(name, "N")
                raise DifffunInputError(
                    f"{name} must be a scalar ({unit}), one value per scenario; got "
                    f"shape {shape}. To run a batch, give it a leading batch axis and "
                    f"map it: jax.vmap(run, in_axes=(df.batch_axes(params, "
                    f"{name!r}),))(params) (under jax.vmap, a batched field left out "
                    "of in_axes arrives here unbatched)"
                )


def check_friction_model(value, field: str = "friction_model") -> None:
    """Raise a clear error unless ``value`` is one of :data:`FRICTION_MODELS`
    (``field``: how the user gave it, e.g. ``"[params] friction_model"``)."""
    if not isinstance(value, str) or value not in FRICTION_MODELS:
        hint = did_you_mean(str(value), FRICTION_MODELS)
        raise DifffunInputError(
            f"{field} must be one of {', '.join(map(repr, FRICTION_MODELS))}; got "
            f"{value!r}{hint}"
        )


def refuse_stick_slip(params, what: str) -> None:
    """Raise a clear error if ``params`` use ``friction_model = "stick_slip"``, which
    only ``simulate`` and ``plan`` integrate event by event."""
    if getattr(params, "friction_model", "tanh") == "stick_slip":
        raise DifffunInputError(
            f"{what} does not support friction_model = 'stick_slip' yet (only "
            "simulate and plan integrate its stick/slip events); use "
            "friction_model = 'tanh' here"
        )


def check_names(names, what: str = "parameter") -> None:
    """Raise a clear error for any name that is not a FunicularParams field."""
    known = FunicularParams.field_names()
    for name in names:
        if name not in known:

            hint = did_you_mean(name, known)
            raise DifffunInputError(
                f"unknown {what} name {name!r}{hint} Known names: {', '.join(known)}"
            )


CASES: dict[str, tuple[float, float, float]] = {
    "A": (1283.0, 39.0, -3.0),
    "B": (39.0, 1283.0, 3.0),
    "C": (661.0, 661.0, 3.0),
}
"""The paper's three cases: name → (wire_length_1 m, wire_length_2 m, initial speed
m/s); :func:`paper_case` builds them."""


def paper(**changes) -> FunicularParams:
    """The paper preset (model.md), with case A's wire lengths; override any field."""
    return FunicularParams().replace(**changes)


def paper_case(case: str, **changes) -> tuple[FunicularParams, float]:
    """Parameters and initial speed (m/s) of the paper's case ``"A"``, ``"B"`` or ``"C"``.

    Raises:
        DifffunInputError: for an unknown case letter.
    """
    key = str(case).strip().upper()
    if key not in CASES:
        raise DifffunInputError(
            f"unknown case {case!r}; the paper's cases are A, B and C"
        )
    l1, l2, v0 = CASES[key]
    params = paper(wire_length_1=l1, wire_length_2=l2).replace(**changes)
    return params, v0


def batch_axes(params: FunicularParams, *names: str, axis: int = 0) -> FunicularParams:
    """An ``in_axes`` prefix for ``jax.vmap``: ``axis`` on ``names``, ``None`` elsewhere.

    Example::

        batch = params.replace(passengers_1=jnp.array([0.0, 75.0, 150.0]))
        jax.vmap(run, in_axes=(df.batch_axes(batch, "passengers_1"),))(batch)
    """

    check_names(names, "parameter")
    spec = jax.tree_util.tree_map(lambda _: None, params)
    if not names:
        return spec
    return eqx.tree_at(
        lambda p: [getattr(p, n) for n in names],
        spec,
        [axis] * len(names),
        is_leaf=lambda x: x is None,
    )
