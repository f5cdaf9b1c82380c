"""Track profile: a slope that changes along the line (issue 7).

The chainage d is measured along the track from the top station (the capstan) downhill,
so a car standing at chainage d hangs on d metres of free wire: car 1 stands at
d1 = l1 = l01 − x1 and car 2 at d2 = l2 = l02 + x2 (model.md's free lengths). The
slope α(d) is piecewise linear between the table's points and constant beyond its ends.
Each car feels the gradient where it stands, g·sin α(d) along the track and
g·cos α(d) into it (friction). Heights follow exactly: the depth below the top station
is D(d) = ∫₀ᵈ sin α(u) du, which has a closed form on each linear piece, so the
potential energy stays consistent with the forces to rounding.

A constant slope is the special case of a one-gradient table, and the model then
reduces to model.md's to rounding (checked in the tests).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from .._errors import DifffunInputError, _is_concrete, check

__all__ = ["TrackProfile"]


def _f64(x):
    return jnp.asarray(x, dtype=float)


def _segment_depth(alpha0, slope_rate, u):
    """∫₀ᵘ sin(α0 + b·w) dw, exact and smooth at b = 0: u·sin(α0 + b·u/2)·sinc(b·u/2)."""
    half = 0.5 * slope_rate * u
    return u * jnp.sin(alpha0 + half) * jnp.sinc(half / jnp.pi)


class TrackProfile(eqx.Module):
    """Slope angle α (rad) as a piecewise-linear function of the chainage d (m).

    Attributes:
        chainage: increasing chainages d_k from the top station, m (d = free wire length
            of a car standing there).
        slope_angle: α_k at each chainage, rad (positive: the track rises towards the
            capstan, as model.md's α).

    Use :meth:`constant` for a uniform gradient and :meth:`two_gradient` for a track
    that changes gradient at one chainage.
    """

    chainage: Array = eqx.field(converter=_f64)
    slope_angle: Array = eqx.field(converter=_f64)

    def __check_init__(self):
        d, a = self.chainage, self.slope_angle
        if d.ndim < 1 or d.shape != a.shape:
            raise DifffunInputError(
                "track profile: chainage (m) and slope_angle (rad) must be 1-D tables of "
                f"equal length; got shapes {d.shape} and {a.shape}"
            )
        if d.shape[-1] < 1:
            raise DifffunInputError("track profile: give at least one (chainage, slope) point")
        if _is_concrete((d, a)):
            dn, an = np.asarray(d), np.asarray(a)
            if not (np.all(np.isfinite(dn)) and np.all(np.isfinite(an))):
                raise DifffunInputError(
                    "track profile: chainage (m) or slope_angle (rad) holds NaN or inf; "
                    "give finite values"
                )
            if np.any(np.diff(dn, axis=-1) <= 0):
                raise DifffunInputError(
                    "track profile: chainage (m) must be strictly increasing; sort the "
                    "table and remove repeated chainages"
                )
            if np.any(np.abs(an) >= np.pi / 2):
                raise DifffunInputError(
                    "track profile: slope_angle must be between -pi/2 and pi/2 rad (it is "
                    "in radians: 7 degrees is 0.12217 rad)"
                )

    @classmethod
    def constant(cls, slope_angle, length: float = 1.0) -> TrackProfile:
        """A uniform gradient (the constant-slope model as a profile)."""
        return cls(jnp.array([0.0, float(length)]), jnp.stack([_f64(slope_angle)] * 2))

    @classmethod
    def two_gradient(
        cls, slope_top, slope_bottom, change_at: float, transition: float = 1.0
    ) -> TrackProfile:
        """α = ``slope_top`` above chainage ``change_at`` (m), ``slope_bottom`` below it,
        joined linearly over ``transition`` metres centred on ``change_at``."""
        h = 0.5 * float(transition)
        return cls(
            jnp.array([0.0, change_at - h, change_at + h, change_at + h + 1.0]),
            jnp.stack([_f64(slope_top), _f64(slope_top), _f64(slope_bottom), _f64(slope_bottom)]),
        )

    def validated(self) -> TrackProfile:
        """The profile with its values checked under jit as well (see FunicularParams)."""
        d = check(
            self.chainage,
            jnp.any(~jnp.isfinite(self.chainage)) | jnp.any(jnp.diff(self.chainage) <= 0),
            "track profile: chainage (m) must be finite and strictly increasing",
        )
        a = check(
            self.slope_angle,
            jnp.any(~jnp.isfinite(self.slope_angle))
            | jnp.any(jnp.abs(self.slope_angle) >= jnp.pi / 2),
            "track profile: slope_angle must be finite and between -pi/2 and pi/2 rad",
        )
        return TrackProfile(d, a)

    def _locate(self, d):
        knots = self.chainage
        n = knots.shape[-1]
        if n == 1:
            return jnp.zeros_like(d, dtype=jnp.int32)
        return jnp.clip(jnp.searchsorted(knots, d, side="right") - 1, 0, n - 2)

    def _rates(self):
        if self.chainage.shape[-1] == 1:
            return jnp.zeros(1)
        return jnp.diff(self.slope_angle) / jnp.diff(self.chainage)

    def slope(self, d):
        """α(d), rad: linear between the points, constant beyond the table's ends."""
        d = _f64(d)
        if self.chainage.shape[-1] == 1:
            return jnp.broadcast_to(self.slope_angle[0], d.shape)
        i = self._locate(d)
        u = jnp.clip(d, self.chainage[0], self.chainage[-1]) - self.chainage[i]
        # α_k + rate_k·u: exactly α_k on a constant piece (so a uniform profile gives
        # the constant-slope model bit for bit).
        return self.slope_angle[i] + self._rates()[i] * u

    def depth(self, d):
        """D(d) = ∫₀ᵈ sin α(u) du, m: how far below the top station chainage d lies
        (measured from chainage 0; beyond the table the end slopes continue)."""
        d = _f64(d)
        knots, alphas = self.chainage, self.slope_angle
        rates = self._rates()
        n = knots.shape[-1]
        # Depth at every knot, from chainage 0 (with the first slope extended above it).
        if n > 1:
            pieces = _segment_depth(alphas[:-1], rates, jnp.diff(knots))
            at_knots = jnp.concatenate([jnp.zeros(1), jnp.cumsum(pieces)])
        else:
            at_knots = jnp.zeros(1)
        at_knots = at_knots + knots[0] * jnp.sin(alphas[0])  # D(knots[0]) from d = 0
        i = self._locate(d)
        below = d < knots[0]
        above = d > knots[-1]
        u = d - knots[i]
        inside = at_knots[i] + _segment_depth(alphas[i], rates[i] if n > 1 else 0.0, u)
        before = (d - knots[0]) * jnp.sin(alphas[0]) + at_knots[0]
        after = (d - knots[-1]) * jnp.sin(alphas[-1]) + at_knots[-1]
        return jnp.where(below, before, jnp.where(above, after, inside))
