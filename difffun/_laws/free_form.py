"""A free-form stop for optimisers: the deceleration is a non-negative B-spline."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from .._errors import DifffunInputError
from ._base import AbstractMotionLaw, Kinematics

# The four pieces of the uniform cubic B-spline, each on r ∈ [0, 1], as power-series
# coefficients (r⁰, r¹, r², r³). Piece q is the part of a basis function on the q-th of
# the four segments it covers.
_PIECES = (
    np.array(
        [
            [0.0, 0.0, 0.0, 1.0],
            [1.0, 3.0, 3.0, -3.0],
            [4.0, 0.0, -6.0, 3.0],
            [1.0, -3.0, 3.0, -1.0],
        ]
    )
    / 6.0
)
_POW = np.arange(4.0)


class FreeFormDeceleration(AbstractMotionLaw):
    """Stop in ``duration`` seconds with a deceleration shaped by N free coefficients.

    The shape is g(t) = Σᵢ softplus(cᵢ)·Bᵢ(t), a cubic B-spline on N + 3 equal segments
    of [0, T] whose N basis functions Bᵢ all lie inside [0, T]. The weights are
    positive, so g ≥ 0, and the law is

        a(t) = −v0 · g(t) / ∫₀ᵀ g dt,

    so the speed falls monotonically from v0 to exactly 0 at T, for any coefficients.
    g and its first two derivatives vanish at t = 0 and t = T: acceleration and jerk are
    continuous (and zero) at both ends; the snap steps at the knots. Every coefficient
    vector is a valid stop, so an optimiser can move them freely; equal coefficients
    give a smooth plateau.

    g is a piecewise cubic, so speed and position are its exact first and second
    antiderivatives (piecewise polynomials of degree 4 and 5, accumulated over the
    segments): the stop distance is exact, not a runtime quadrature. The breakpoints
    are the N + 4 knots.

    Attributes:
        coefficients: c, shape (N,), N ≥ 1, dimensionless (the weights are softplus(c),
            so only their ratios matter).
        duration: T > 0, s.
    """

    _shapes = {"coefficients": (1, "-"), "duration": (0, "s")}

    coefficients: Array = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float))
    duration: Array = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float))

    def __check_init__(self):
        if self.coefficients.ndim != 1 or self.coefficients.shape[0] < 1:
            raise DifffunInputError(
                "FreeFormDeceleration: coefficients must be a 1-D array of N >= 1 "
                f"numbers; got shape {self.coefficients.shape}"
            )
        if self.duration.ndim != 0:
            raise DifffunInputError(
                "FreeFormDeceleration: duration (s) must be a scalar"
            )

    @property
    def _segments(self) -> int:
        return self.coefficients.shape[0] + 3

    def end_time(self, v0):
        return self.duration + 0.0 * jnp.asarray(v0, dtype=float)

    def breakpoints(self, v0):
        knots = jnp.linspace(0.0, 1.0, self._segments + 1) * self.duration
        return knots + 0.0 * jnp.asarray(v0, dtype=float)

    def _tables(self):
        """Per segment: power coefficients of g(r), and the integrals at its start."""
        m = self._segments
        w = jax.nn.softplus(self.coefficients)
        padded = jnp.concatenate([jnp.zeros(3), w, jnp.zeros(3)])
        # Segment j carries piece q of basis function j − q.
        index = np.arange(m)[:, None] - np.arange(4)[None, :] + 3
        alpha = padded[index] @ _PIECES  # (m, 4): g on segment j in powers of r
        h = self.duration / m
        # Over a whole segment (r from 0 to 1), per unit h:
        p1 = alpha @ (1.0 / (_POW + 1))  # ∫g dr
        p2 = alpha @ (1.0 / ((_POW + 1) * (_POW + 2)))  # ∫∫g dr dr
        g1 = jnp.concatenate([jnp.zeros(1), jnp.cumsum(h * p1)])  # ∫₀ g dt at knots
        g2_step = h * g1[:-1] + h * h * p2
        g2 = jnp.concatenate([jnp.zeros(1), jnp.cumsum(g2_step)])  # ∫₀∫₀ g at knots
        return alpha, g1, g2, h

    def profile(self, t, v0) -> Kinematics:
        T = self.duration
        m = self._segments
        alpha, g1, g2, h = self._tables()
        total = g1[-1]  # ∫₀ᵀ g dt, the same sum that ends the speed at T
        moving = t < T
        tc = jnp.where(moving, t, T)  # not minimum(): see _base.kinematics
        j = jnp.clip(jnp.floor(tc / h), 0, m - 1).astype(int)
        r = tc / h - j
        a = alpha[j]  # (..., 4)
        # Powers by repeated products, not r ** [0, 1, 2, 3]: the derivative of
        # r ** 0 at r = 0 is 0 * inf = NaN in JAX, which poisons every jvp in t.
        r1 = r[..., None]
        rp = jnp.concatenate([jnp.ones_like(r1), r1, r1 * r1, r1 * r1 * r1], axis=-1)
        g = jnp.sum(a * rp, axis=-1)
        dg = jnp.sum(a[..., 1:] * _POW[1:] * rp[..., :-1], axis=-1)
        i1 = jnp.sum(a * rp * r[..., None] / (_POW + 1), axis=-1)
        i2 = jnp.sum(a * rp * r[..., None] ** 2 / ((_POW + 1) * (_POW + 2)), axis=-1)
        G1 = g1[j] + h * i1
        G2 = g2[j] + h * g1[j] * r + h * h * i2
        position = v0 * (tc - G2 / total)
        zero = jnp.zeros_like(position)
        return Kinematics(
            position=position,
            speed=jnp.where(moving, v0 * (1 - G1 / total), zero),
            acceleration=jnp.where(moving, -v0 * g / total, zero),
            jerk=jnp.where(moving, -v0 * dg / (h * total), zero),
        )


class FreeFormStop(AbstractMotionLaw):
    """A free-form stop that covers a given distance, whatever its shape.

    The shape is that of :class:`FreeFormDeceleration` (a non-negative cubic B-spline
    deceleration with N free coefficients). Its stop distance is |v0|·T·(1 − ρ), with ρ
    the normalised centroid of the shape, so the duration follows from the distance:
    T = D / (|v0|·(1 − ρ)). An optimiser can then trade the shape against comfort
    while the imposed body always stops in exactly ``distance`` metres (formulation 1
    of the tuning problem becomes much better conditioned than with T free).

    Attributes:
        coefficients: c, shape (N,), as for :class:`FreeFormDeceleration`.
        distance: D > 0, m.
    """

    _shapes = {"coefficients": (1, "-"), "distance": (0, "m")}

    coefficients: Array = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float))
    distance: Array = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float))

    def _law(self, v0) -> FreeFormDeceleration:
        self.check_shapes()
        unit = FreeFormDeceleration(self.coefficients, 1.0)
        _, g1, g2, _ = unit._tables()
        rho = g2[-1] / g1[-1]
        speed = jnp.abs(jnp.asarray(v0, dtype=float))
        moving = speed > 0
        # v0 = 0: nothing to stop; any finite duration gives the zero profile.
        duration = jnp.where(
            moving, self.distance / (jnp.where(moving, speed, 1.0) * (1.0 - rho)), 1.0
        )
        return FreeFormDeceleration(self.coefficients, duration)

    def end_time(self, v0):
        return self._law(v0).end_time(v0)

    def breakpoints(self, v0):
        return self._law(v0).breakpoints(v0)

    def profile(self, t, v0) -> Kinematics:
        return self._law(v0).profile(t, v0)
