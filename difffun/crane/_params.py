"""Crane parameters, controller gains, actuator limits and scenarios, with validation.

Every class here is an equinox Module whose fields are float64 arrays, so each is a
pytree that ``jit``, ``vmap`` and ``grad`` work through. Values are checked by
``validate()`` (eagerly a :class:`~difffun.DifffunInputError`, under ``jit`` an equinox
runtime error with the same message); the lower-case constructors :func:`crane_params`,
:func:`crane_gains`, :func:`actuator_limits` and :func:`crane_scenario` build *and*
validate in one go.
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._errors import DifffunInputError, check, did_you_mean

__all__ = [
    "CraneParams",
    "CraneGains",
    "ActuatorLimits",
    "CraneScenario",
    "crane_params",
    "crane_gains",
    "actuator_limits",
    "crane_scenario",
    "slide_run",
    "SLIDE_RUNS",
    "SLIDE_TARGET",
    "PARAM_UNITS",
]


def _f64(x) -> Array:
    return jnp.asarray(x, dtype=jnp.float64)


def _replace_checked(module, known: tuple[str, ...], what: str, changes: dict):
    for name in changes:
        if name not in known:

            hint = did_you_mean(name, known)
            raise DifffunInputError(
                f"unknown {what} name {name!r}{hint} Known names: {', '.join(known)}"
            )
    return dataclasses.replace(module, **changes)


def _finite(value, name: str, unit: str):
    return check(
        value,
        ~jnp.isfinite(value),
        f"{name} is NaN or infinite; give a finite value in {unit}",
    )


def _positive(value, name: str, unit: str, hint: str = ""):
    value = _finite(value, name, unit)
    return check(
        value,
        value <= 0,
        f"{name} must be > 0 {unit}; got a value <= 0. "
        + (hint or f"Fix the sign or the unit of {name}"),
    )


def _nonnegative(value, name: str, unit: str):
    value = _finite(value, name, unit)
    return check(
        value,
        value < 0,
        f"{name} must be >= 0 {unit}; got a negative value. Fix its sign",
    )


#: Unit of every CraneParams field.
PARAM_UNITS: dict[str, str] = {
    "cart_mass": "kg",
    "payload_mass": "kg",
    "drum_radius": "m",
    "drum_inertia": "kg m^2",
    "gravity": "m/s^2",
    "reference_length": "m",
}


class CraneParams(eqx.Module):
    """Physical parameters of the gantry crane (crane.md, "Model"), SI units.

    Attributes:
        cart_mass: cart mass M, kg (slides: 6 kg in runs 1-2, 15 kg in run 3).
        payload_mass: payload mass m, kg (slides: 1 kg, 2 kg in run 3).
        drum_radius: winch drum radius r, m. Not given by the slides; the default
            0.05 m is a laboratory-scale drum.
        drum_inertia: winch drum inertia I_p, kg m². Not given by the slides; the
            default 0.005 kg m² is a 0.05 m steel drum with its motor rotor. With it
            the drum angle sees the inertia m r² + I_p = 0.0075 kg m² for m = 1 kg.
        gravity: g, m/s².
        reference_length: l0, the cable length at drum angle φ = 0, m, so that
            l = l0 + r·φ. It only fixes where φ is measured from (the dynamics depend
            on l alone); the default is 0.5 m.

    Build with :func:`crane_params` (validates) or the class itself (does not); change
    fields with :meth:`replace`.
    """

    cart_mass: Float[Array, ...] = eqx.field(converter=_f64, default=6.0)
    payload_mass: Float[Array, ...] = eqx.field(converter=_f64, default=1.0)
    drum_radius: Float[Array, ...] = eqx.field(converter=_f64, default=0.05)
    drum_inertia: Float[Array, ...] = eqx.field(converter=_f64, default=0.005)
    gravity: Float[Array, ...] = eqx.field(converter=_f64, default=9.81)
    reference_length: Float[Array, ...] = eqx.field(converter=_f64, default=0.5)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """The parameter names, as used in JSON output."""
        return tuple(f.name for f in dataclasses.fields(cls))

    def replace(self, **changes) -> CraneParams:
        """A copy with some fields changed; unknown names raise a clear error."""
        return _replace_checked(self, self.field_names(), "crane parameter", changes)

    def to_dict(self) -> dict[str, float]:
        """Plain-float dict of every field (for JSON); needs concrete scalar values."""
        return {name: float(getattr(self, name)) for name in self.field_names()}

    def validate(self) -> CraneParams:
        """Check every value and return the (checked) parameters.

        Every field must be finite and > 0 except ``reference_length``, which must be
        finite. Raises :class:`~difffun.DifffunInputError` eagerly, or an equinox
        runtime error with the same message under ``jit``/``vmap``; use the returned
        object.
        """
        fields = {}
        for name in self.field_names():
            value, unit = getattr(self, name), PARAM_UNITS[name]
            if name == "reference_length":
                fields[name] = _finite(value, name, unit)
            else:
                fields[name] = _positive(value, name, unit)
        return dataclasses.replace(self, **fields)


def crane_params(**values) -> CraneParams:
    """Validated :class:`CraneParams`: any field by name, the rest at their defaults.

    Raises:
        DifffunInputError: unknown field name, or a non-finite / non-positive value
            (the message names the field, its unit and the fix).
    """
    return CraneParams().replace(**values).validate()


class CraneGains(eqx.Module):
    """Gains of the IDA-PBC controller (crane.md, "IDA-PBC").

    The shaped potential is V_d = m g l (1 − cos θ) + ½ K_x (x − x*)² + ½ K_φ (φ − φ*)²
    and the injected damping is u_di = −K_v Gᵀ ∇_p H_d = −K_v (ẋ, φ̇).

    Attributes:
        K_x: cart position stiffness, N/m.
        K_phi: drum angle stiffness, N m/rad (K_φ/r² N/m on the cable length).
        K_v: 2×2 symmetric positive semi-definite damping matrix on (ẋ, φ̇); units
            N s/m (1,1), N s (off-diagonal, force per rad/s and torque per m/s),
            N m s/rad (2,2).

    There are no defaults here, since good gains depend on the masses and the target;
    :func:`~difffun.crane.default_gains` gives the documented ones.
    """

    K_x: Float[Array, ...] = eqx.field(converter=_f64)
    K_phi: Float[Array, ...] = eqx.field(converter=_f64)
    K_v: Float[Array, "... 2 2"] = eqx.field(converter=_f64)

    def __check_init__(self):
        if jnp.shape(self.K_v)[-2:] != (2, 2):
            raise DifffunInputError(
                f"K_v must be a 2x2 matrix on (x_dot, phi_dot); got shape "
                f"{jnp.shape(self.K_v)}. For diagonal damping write "
                "K_v=[[d_x, 0], [0, d_phi]]"
            )

    def replace(self, **changes) -> CraneGains:
        """A copy with some gains changed; unknown names raise a clear error."""
        return _replace_checked(self, ("K_x", "K_phi", "K_v"), "gain", changes)

    def to_dict(self) -> dict:
        """Plain floats / nested lists (for JSON); needs concrete values."""
        return {
            "K_x": float(self.K_x),
            "K_phi": float(self.K_phi),
            "K_v": [[float(v) for v in row] for row in self.K_v],
        }

    def validate(self) -> CraneGains:
        """Check K_x > 0, K_φ > 0, K_v finite, symmetric and positive semi-definite."""
        k_x = _positive(self.K_x, "K_x", "N/m", "Give a positive cart stiffness")
        k_phi = _positive(
            self.K_phi, "K_phi", "N m/rad", "Give a positive drum stiffness"
        )
        k_v = _finite(self.K_v, "K_v", "N s/m, N s, N m s/rad")
        k_v = check(
            k_v,
            jnp.abs(k_v[..., 0, 1] - k_v[..., 1, 0])
            > 1e-12 * (1 + jnp.abs(k_v[..., 0, 1])),
            "K_v must be symmetric; use (K_v + K_v.T)/2",
        )
        k_v = check(
            k_v,
            (k_v[..., 0, 0] < 0)
            | (k_v[..., 1, 1] < 0)
            | (k_v[..., 0, 0] * k_v[..., 1, 1] < k_v[..., 0, 1] ** 2),
            "K_v must be positive semi-definite (damping may not inject energy): "
            "need K_v[0,0] >= 0, K_v[1,1] >= 0 and det(K_v) >= 0",
        )
        return CraneGains(K_x=k_x, K_phi=k_phi, K_v=k_v)


def crane_gains(K_x, K_phi, K_v) -> CraneGains:
    """Validated :class:`CraneGains` (N/m, N m/rad, 2×2 damping on (ẋ, φ̇)).

    Raises:
        DifffunInputError: a wrong shape or a bad value.
    """
    return CraneGains(K_x=K_x, K_phi=K_phi, K_v=K_v).validate()


class ActuatorLimits(eqx.Module):
    """Smooth saturation of the crane's inputs.

    The applied input is ``u = u* + c·tanh((u_raw − u*)/c)`` per channel, with u* the
    input that holds the target (0 for F_x, −m g r for τ) and c = limit − |u*|. So
    |F_x| < max_force and |τ| < max_torque always, and the target equilibrium is exact
    (a saturation of the whole τ would shift it, since τ* ≠ 0 holds the payload up).

    Attributes:
        max_force: bound on |F_x|, N.
        max_torque: bound on |τ|, N m; must exceed the holding torque m g r.
    """

    max_force: Float[Array, ...] = eqx.field(converter=_f64, default=20.0)
    max_torque: Float[Array, ...] = eqx.field(converter=_f64, default=1.5)

    def to_dict(self) -> dict[str, float]:
        """Plain floats (for JSON)."""
        return {
            "max_force": float(self.max_force),
            "max_torque": float(self.max_torque),
        }

    def validate(self) -> ActuatorLimits:
        """Check both limits are finite and > 0."""
        return ActuatorLimits(
            max_force=_positive(self.max_force, "max_force", "N"),
            max_torque=_positive(self.max_torque, "max_torque", "N m"),
        )


def actuator_limits(max_force=20.0, max_torque=1.5) -> ActuatorLimits:
    """Validated :class:`ActuatorLimits` (N, N m)."""
    return ActuatorLimits(max_force=max_force, max_torque=max_torque).validate()


class CraneScenario(eqx.Module):
    """One crane run: parameters, initial configuration and the target.

    Attributes:
        params: the :class:`CraneParams`.
        initial: (θ0 rad, x0 m, l0 m), the initial configuration.
        initial_rates: (θ̇0 rad/s, ẋ0 m/s, l̇0 m/s); zero (at rest) by default.
        target: (x* m, l* m); the target angle is always θ* = 0 (payload below the
            cart), the only equilibrium V_d allows.
    """

    params: CraneParams
    initial: Float[Array, "... 3"] = eqx.field(converter=_f64)
    target: Float[Array, "... 2"] = eqx.field(converter=_f64)
    initial_rates: Float[Array, "... 3"] = eqx.field(
        converter=_f64, default=(0.0, 0.0, 0.0)
    )

    def __check_init__(self):
        for name, n in (("initial", 3), ("target", 2), ("initial_rates", 3)):
            shape = jnp.shape(getattr(self, name))
            if shape[-1:] != (n,):
                raise DifffunInputError(
                    f"{name} must have {n} entries (last axis); got shape {shape}"
                )

    def validate(self) -> CraneScenario:
        """Check the parameters, 0 < l, |θ0| < 90° and finite values."""
        params = self.params.validate()
        initial = _finite(self.initial, "initial", "(rad, m, m)")
        initial = check(
            initial,
            jnp.abs(initial[..., 0]) >= jnp.pi / 2,
            "initial angle theta0 must be between -pi/2 and pi/2 rad (it is in "
            "radians, not degrees: 30 degrees is 0.5236 rad)",
        )
        initial = check(
            initial,
            initial[..., 2] <= 0,
            "initial cable length l0 must be > 0 m; the payload hangs below the cart",
        )
        target = _finite(self.target, "target", "(m, m)")
        target = check(
            target, target[..., 1] <= 0, "target cable length l* must be > 0 m"
        )
        rates = _finite(self.initial_rates, "initial_rates", "(rad/s, m/s, m/s)")
        return CraneScenario(
            params=params, initial=initial, target=target, initial_rates=rates
        )


def crane_scenario(params: CraneParams, initial, target, initial_rates=(0.0, 0.0, 0.0)):
    """Validated :class:`CraneScenario`.

    Args:
        params: crane parameters.
        initial: (θ0 rad, x0 m, l0 m).
        target: (x* m, l* m).
        initial_rates: (θ̇0 rad/s, ẋ0 m/s, l̇0 m/s).

    Raises:
        DifffunInputError: wrong shapes or bad values.
    """
    return CraneScenario(
        params=params, initial=initial, target=target, initial_rates=initial_rates
    ).validate()


#: The slides' target configuration (x* m, l* m); θ* = 0.
SLIDE_TARGET: tuple[float, float] = (0.5, 0.7)

#: The slides' runs: (payload m kg, cart M kg, θ0 deg, x0 m, l0 m).
SLIDE_RUNS: dict[int, tuple[float, float, float, float, float]] = {
    1: (1.0, 6.0, 10.0, 0.8, 0.5),
    2: (1.0, 6.0, 30.0, 1.5, 0.9),
    3: (2.0, 15.0, 30.0, 1.5, 0.9),
}


def slide_run(number: int, params: CraneParams | None = None) -> CraneScenario:
    """The slides' run 1, 2 or 3 (crane.md) as a validated :class:`CraneScenario`.

    Args:
        number: 1, 2 or 3.
        params: parameters whose r, I_p, g and l0 to use (the run sets the two masses);
            defaults to :class:`CraneParams`'s defaults.

    Raises:
        DifffunInputError: for another run number.
    """
    try:
        key = int(number)
    except (TypeError, ValueError):
        key = None
    if key not in SLIDE_RUNS:
        raise DifffunInputError(
            f"unknown slide run {number!r}; the slides have runs 1, 2 and 3"
        )
    m, cart, theta_deg, x0, l0 = SLIDE_RUNS[key]
    base = CraneParams() if params is None else params
    return crane_scenario(
        base.replace(payload_mass=m, cart_mass=cart),
        (math.radians(theta_deg), x0, l0),
        SLIDE_TARGET,
    )
