"""One experiment as the compiled residual function sees it: the model at the fitted
coordinates, its outputs at the log times (through the drives' own ``motion``) and
the exact Jacobian by forward mode through diffrax."""

from __future__ import annotations

import math

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from .._engine import programs
from .._engine.drives import CapstanKinematics, MotorTorque
from .._engine.solve import SolverOptions, integrate
from .._errors import checks_already_made
from .._laws import AbstractMotionLaw, Kinematics
from .._plant import model
from .._plant.params import FunicularParams


class _Data(eqx.Module):
    """The arrays of one experiment (all dynamic: new values never retrace)."""

    params: FunicularParams  # known values; fitted fields are overwritten
    drive: CapstanKinematics | MotorTorque
    v0: jax.Array  # torque input: initial speed (m/s), or Θ̇(0) (rad/s) if v0_is_rate
    corr_scale: jax.Array  # unit of the input-correction coordinates (rad/s or N m)
    ts: jax.Array
    input_base: jax.Array  # the smoothed input at ts: (3, n) Θ, Θ̇, Θ̈, or (1, n) M
    input_corr: jax.Array  # its correction basis at ts: (3 or 1, n, K)
    measured: jax.Array  # (channels, samples)
    ref: jax.Array  # (fitted,) reference values of the transform
    scale: jax.Array  # (fitted,) affine scales (unused for log-transformed)
    # Windows of a long log (see identify's ``window``): which samples count, the
    # start state (fitted: reference + scale·coordinates) and the log's start speed
    # (rate if v0_is_rate or in capstan mode) that fixes the static elongations.
    weight: jax.Array | None = None
    y0_ref: jax.Array | None = None
    y0_scale: jax.Array | None = None
    v0_statics: jax.Array | None = None


class _Structure(eqx.Module):
    """What fixes the compiled shapes and code (all static)."""

    fit: tuple = eqx.field(static=True)
    logscale: tuple = eqx.field(static=True)
    channels: tuple = eqx.field(static=True)
    offsets: tuple = eqx.field(static=True)
    mode: str = eqx.field(static=True)
    v0_is_rate: bool = eqx.field(static=True)
    options: SolverOptions = eqx.field(static=True)
    free_start: bool = eqx.field(static=True, default=False)
    masked: bool = eqx.field(static=True, default=False)


def _values(theta, ref, scale, logscale):
    """Fitted parameter values from the optimiser's coordinates."""
    out = []
    for i, is_log in enumerate(logscale):
        out.append(
            ref[i] * jnp.exp(theta[i]) if is_log else ref[i] + scale[i] * theta[i]
        )
    return out


def _values_np(theta, ref, scale, logscale):
    return [
        r * math.exp(t) if lg else r + s * t
        for t, r, s, lg in zip(theta, ref, scale, logscale, strict=True)
    ]


def _phys(theta, ref, scale, logscale, fit):
    return dict(
        zip(
            fit,
            (float(v) for v in _values_np(theta, ref, scale, logscale)),
            strict=True,
        )
    )


def _model_of(theta, data: _Data, s: _Structure):
    """Parameters, drive, v0 and input correction at θ = (physical, correction)."""
    n = len(s.fit)
    k = data.input_corr.shape[-1]
    vals = _values(theta[:n], data.ref, data.scale, s.logscale)
    p = data.params.replace(**dict(zip(s.fit, vals, strict=True)))
    corr = data.corr_scale * theta[n : n + k]
    if s.mode == "capstan":
        law = eqx.tree_at(
            lambda w: (w.radius, w.corr), data.drive.law, (p.capstan_radius, corr)
        )
        drive = CapstanKinematics(law)
        v0 = p.capstan_radius * law.angle(0.0, 1)
    else:
        torque = eqx.tree_at(lambda f: f.corr, data.drive.torque, corr)
        drive = MotorTorque(torque, data.drive.stop_time)
        v0 = data.v0 * p.capstan_radius if s.v0_is_rate else data.v0
    return p, drive, v0, corr


def _signals(m, radius):
    """The logged channels of a drive's :class:`~difffun._engine.drives.Motion`."""
    return {
        "capstan_angle": m.s / radius,
        "capstan_speed": m.vs / radius,
        "capstan_acceleration": m.acc_s / radius,
        "car1_position": m.x1,
        "car1_speed": m.v1,
        "car1_acceleration": m.a1,
        "car2_position": m.x2,
        "car2_speed": m.v2,
        "car2_acceleration": m.a2,
        "wire1_tension": m.tension1,
        "wire2_tension": m.tension2,
        "motor_torque": m.torque,
    }


class _HeldRim(AbstractMotionLaw):
    """The capstan input at one log sample as a law (Θ, Θ̇, Θ̈ held, rad, rad/s,
    rad/s²), so that CapstanKinematics.motion gives the outputs there."""

    angle: jax.Array
    radius: jax.Array

    def profile(self, t, v0):
        z = jnp.zeros_like(t)
        r = self.radius
        a = self.angle
        return Kinematics(r * a[0] + z, r * a[1] + z, r * a[2] + z, z)

    def end_time(self, v0):
        return jnp.zeros(())

    def breakpoints(self, v0):
        return jnp.zeros((0,))


class _HeldTorque(eqx.Module):
    """The motor torque at one log sample (N m), held, for MotorTorque.motion."""

    value: jax.Array

    def __call__(self, t, state=None, params=None):
        return self.value


def _observe(p, st, mode, ys, inp):
    """Every signal at the log times from the saved states ``ys`` and the input's
    samples ``inp`` there ((3, n) Θ, Θ̇, Θ̈, or (1, n) M): the drives' own
    ``motion`` (no model formula is written here), fed the input held at each
    sample. Feeding them the spline drive instead gives the same values (to 1e-11)
    and run time, but its compiled graph evaluates the spline and its correction
    under the Jacobian's tangents: 0.5 to 5 s more compilation (CPU) per fit of a
    windowed 60 s log on two shared cores."""

    def one(y, u):
        if mode == "capstan":
            drive = CapstanKinematics(_HeldRim(u, p.capstan_radius))
        else:
            drive = MotorTorque(_HeldTorque(u[0]))
        return drive.motion(jnp.zeros(()), y, p, st, jnp.zeros(()))

    return _signals(jax.vmap(one)(ys, inp.T), p.capstan_radius)


def _start(theta, data: _Data, s: _Structure, p, drive, v0):
    """Statics and initial state: steady motion at v0, or (a window of a long log)
    the fitted start state, with the statics of the log's own start."""
    if not s.free_start:
        st = model.initial_statics(p, v0)
        return st, drive.initial_state(p, st, v0)
    rate = s.mode == "capstan" or s.v0_is_rate
    v_log = data.v0_statics * p.capstan_radius if rate else data.v0_statics
    st = model.initial_statics(p, v_log)
    k = data.input_corr.shape[-1]
    y0 = data.y0_ref + data.y0_scale * theta[len(s.fit) + k :]
    return st, y0


def _solve(theta, data: _Data, s: _Structure):
    p, drive, v0, corr = _model_of(theta, data, s)
    st, y0 = _start(theta, data, s, p, drive, v0)

    def field(t, y, args):
        return drive.vector_field(t, y, p, st, v0)

    ts = data.ts
    sol = integrate(field, y0, ts[0], ts[-1], ts, options=s.options)
    return p, st, corr, sol


def _predict(theta, data: _Data, s: _Structure):
    """The model's channels (channels, n) at the log times, and whether it ran."""
    p, st, corr, sol = _solve(theta, data, s)
    sig = _observe(p, st, s.mode, sol.ys, data.input_base + data.input_corr @ corr)
    pred = jnp.stack([sig[c] for c in s.channels])
    ok = (
        (sol.result == diffrax.RESULTS.successful)
        & (st.tension1 > 0)
        & (st.tension2 > 0)
        & jnp.all(jnp.isfinite(pred))
    )
    return pred, ok, sol.ys


def _residual_parts(theta, data: _Data, s: _Structure):
    pred, ok, ys = _predict(theta, data, s)
    r = pred - data.measured
    mask = jnp.asarray(s.offsets, dtype=bool)[:, None]
    # Profile out the arbitrary origin of position channels (exact: it is linear).
    if s.masked:  # a window: only its own samples count (the first is the last one's)
        w = data.weight[None, :]
        mean = jnp.sum(w * r, axis=1, keepdims=True) / jnp.sum(w)
        r = w * jnp.where(mask, r - mean, r)
    else:
        r = jnp.where(mask, r - jnp.mean(r, axis=1, keepdims=True), r)
    r = jnp.where(ok, r, 0.0)
    return r, (r, ok, pred, ys)


def _residuals_and_jacobian(theta, data: _Data, s: _Structure):
    """Residuals r_c (SI units, per channel), and per channel the Gauss–Newton pieces
    J_cᵀr_c and J_cᵀJ_c of the exact Jacobian (forward mode: one tangent per
    coordinate), validity, prediction. Weights are applied outside, so re-estimating
    a noise level needs no new solve.

    One compiled program per experiment structure (:func:`programs.call`: kept
    between processes by the command line). Its runtime checks are made before it:
    the log's times are strictly increasing (``Log``), so diffrax's check of the save
    grid holds, and a θ that makes the model fail gives ``ok`` False, not an error.
    """
    return programs.call(
        "identify-residuals", _residuals_and_jacobian_of, theta, data, s
    )


def _residuals_and_jacobian_of(theta, data: _Data, s: _Structure):
    with checks_already_made():
        jac, (r, ok, pred, ys) = jax.jacfwd(
            lambda th: _residual_parts(th, data, s), has_aux=True
        )(theta)
    jac = jnp.where(ok, jac, 0.0)
    grad = jnp.einsum("cnp,cn->cp", jac, r)
    info = jnp.einsum("cnp,cnq->cpq", jac, jac)
    return r, grad, info, ok, pred, ys
