"""The funicular's equations (model.md) as small pure JAX functions.

Conventions: x1, x2 are the car positions along the track from where each car stands at
t = 0 (x1 > 0 is car 1 going up, x2 > 0 is car 2 going down); ``s = R·Θ`` is the capstan
rim position, so the capstan angle is ``s / R``. Speeds and accelerations carry the same
signs. Every function broadcasts over leading batch axes.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array

from .params import FunicularParams

__all__ = [
    "Statics",
    "smooth_sign",
    "friction_sign",
    "normal_forces",
    "car_forces",
    "frictions",
    "STUCK",
    "IMPOSED",
    "free_lengths",
    "car_masses",
    "capstan_inertia",
    "stiffnesses",
    "initial_statics",
    "tensions",
    "car_accelerations",
    "required_tension_1",
    "required_tension_2",
    "motor_torque",
    "energies",
    "powers",
    "power_terms",
    "slope_angles",
    "heights",
    "one_sided",
    "linear_tension_for",
    "linear_tensions",
]


def smooth_sign(p: FunicularParams, v):
    """s(v) = tanh(v / v_ε): the regularised sign of the Coulomb friction."""
    return jnp.tanh(v / p.friction_velocity_scale)


#: Phase codes of ``FunicularParams.friction_phase`` (one per car) under
#: ``friction_model = "stick_slip"``: +1 / −1 sliding with friction −μN·(±1), STUCK
#: held by stiction (a = 0, the friction is whatever holds the car), and for a car
#: whose motion is imposed (the planner's) IMPOSED + σ, σ ∈ {−1, 0, 1}: friction
#: −μN·sign(v), and −μN·σ while the law holds it at rest (|v| ≤ IMPOSED_REST_SPEED;
#: stiction keeps the sliding value, which is inside its band, so the wire force does
#: not step when the law stops; σ is the sign of the initial speed).
STUCK = 0.0
IMPOSED = 3.0
#: An imposed car slower than this (m/s) is at rest for its friction: a law's own
#: rounding near its end (speeds of 1e-16 m/s of either sign) must not flip it.
IMPOSED_REST_SPEED = 1e-9


def friction_sign(p: FunicularParams, v):
    """The sign the sliding friction takes at speed ``v`` (m/s) without a phase:
    tanh(v/v_ε) (``"tanh"``) or sign(v) (``"stick_slip"``)."""
    if p.friction_model == "stick_slip":
        return jnp.sign(v)
    return smooth_sign(p, v)


def normal_forces(p: FunicularParams, x1, x2, m1, m2):
    """The normal forces m_i·g·cos α_i on the track, N."""
    a1, a2 = slope_angles(p, x1, x2)
    return m1 * p.gravity * jnp.cos(a1), m2 * p.gravity * jnp.cos(a2)


def _sliding_sign(p: FunicularParams, v, code):
    """The friction's sign (−friction/(μN)) for a car at speed v in phase ``code``
    (None: no phase, :func:`friction_sign`); 0 for a stuck car."""
    if code is None:
        return friction_sign(p, v)
    at_rest = code - IMPOSED
    imposed = jnp.where(jnp.abs(v) <= IMPOSED_REST_SPEED, at_rest, jnp.sign(v))
    return jnp.where(code >= IMPOSED - 1, imposed, code)


def _phase_code(p: FunicularParams, car: int):
    return None if p.friction_phase is None else p.friction_phase[car - 1]


def _law_sign(p: FunicularParams, v, code):
    """The friction's sign in a required tension (the force that makes a car follow
    a given motion): the imposed car's phase rule, else :func:`friction_sign` of v
    (so a car's required force at rest has no friction, whatever phase the
    integrated cars are in)."""
    if code is None:
        return friction_sign(p, v)
    return jnp.where(code >= IMPOSED - 1, _sliding_sign(p, v, code), friction_sign(p, v))


def frictions(p: FunicularParams, v1, v2, n1, n2, f1, f2):
    """Friction force on each car (N, along its motion's axis).

    ``n_i`` the normal forces, ``f_i`` every other force on the car (wire, gravity,
    damping), N. Without a phase (``p.friction_phase`` None): −μ·n·s(v), s the
    model's sign (:func:`friction_sign`). With one (stick–slip, set per phase by the
    simulation): sliding −μ·n·(±1), or for a STUCK car −f, which holds it.
    """
    codes = (_phase_code(p, 1), _phase_code(p, 2))
    out = []
    for v, n, f, code in zip((v1, v2), (n1, n2), (f1, f2), codes, strict=True):
        sliding = -p.rolling_friction * n * _sliding_sign(p, v, code)
        out.append(sliding if code is None else jnp.where(code == STUCK, -f, sliding))
    return tuple(out)


def slope_angles(p: FunicularParams, x1, x2):
    """Slope angle (rad) under car 1 and car 2: the constant ``slope_angle``, or the
    track profile at each car's chainage (= its free wire length, see TrackProfile)."""
    if p.track is None:
        return p.slope_angle, p.slope_angle
    l1, l2 = free_lengths(p, x1, x2)
    return p.track.slope(l1), p.track.slope(l2)


def heights(p: FunicularParams, x1, x2):
    """Heights h1, h2 (m) of the cars above where they stood at t = 0.

    Constant slope: h1 = x1·sin α, h2 = −x2·sin α (model.md). With a track profile,
    h_i = D(l0i) − D(l_i), D the depth below the top station.
    """
    if p.track is None:
        sin_a = jnp.sin(p.slope_angle)
        return x1 * sin_a, -x2 * sin_a
    l1, l2 = free_lengths(p, x1, x2)
    depth = p.track.depth
    return depth(p.wire_length_1) - depth(l1), depth(p.wire_length_2) - depth(l2)


def free_lengths(p: FunicularParams, x1, x2):
    """Free wire lengths l1 = l01 − x1 and l2 = l02 + x2, m."""
    return p.wire_length_1 - x1, p.wire_length_2 + x2


def car_masses(p: FunicularParams, x1, x2):
    """Car masses, kg, each with half of its own free wire."""
    l1, l2 = free_lengths(p, x1, x2)
    rho = p.wire_mass_per_length
    m1 = p.car_mass + p.passengers_1 * p.passenger_mass + rho * l1 / 2
    m2 = p.car_mass + p.passengers_2 * p.passenger_mass + rho * l2 / 2
    return m1, m2


def capstan_inertia(p: FunicularParams):
    """I = I_c + ρ·(l01 + l02)·R²/2, kg m² (the other halves of both wires), plus the
    gearbox's reflected inertia i²·(J_m + J_gear) + J_wheel when there is one."""
    inertia = (
        p.capstan_inertia
        + p.wire_mass_per_length
        * (p.wire_length_1 + p.wire_length_2)
        * p.capstan_radius**2
        / 2
    )
    if p.gearbox is not None:
        inertia = inertia + p.gearbox.reflected_inertia
    return inertia


def stiffnesses(p: FunicularParams, x1, x2):
    """Wire stiffnesses k_i = E·A / l_i, N/m."""
    l1, l2 = free_lengths(p, x1, x2)
    ea = p.wire_modulus * p.wire_area
    return ea / l1, ea / l2


def _load_1(p, x1, v1, m1):
    """Gravity and car damping on car 1 (all but the wire and friction), N."""
    a, _ = slope_angles(p, x1, jnp.zeros_like(x1))
    return -m1 * p.gravity * jnp.sin(a) - p.car_damping * v1


def _load_2(p, x2, v2, m2):
    """Gravity and car damping on car 2 (all but the wire and friction), N."""
    _, a = slope_angles(p, jnp.zeros_like(x2), x2)
    return m2 * p.gravity * jnp.sin(a) - p.car_damping * v2


def _resistance_1(p, x1, v1, m1):
    """Gravity, sliding friction (sign of v1, or of its phase) and car damping on
    car 1 (all but the wire), N."""
    g = p.gravity
    a, _ = slope_angles(p, x1, jnp.zeros_like(x1))
    return (
        -m1 * g * jnp.sin(a)
        - p.rolling_friction * m1 * g * jnp.cos(a) * _law_sign(p, v1, _phase_code(p, 1))
        - p.car_damping * v1
    )


def _resistance_2(p, x2, v2, m2):
    """Gravity, sliding friction (sign of v2, or of its phase) and car damping on
    car 2 (all but the wire), N."""
    g = p.gravity
    _, a = slope_angles(p, jnp.zeros_like(x2), x2)
    return (
        m2 * g * jnp.sin(a)
        - p.rolling_friction * m2 * g * jnp.cos(a) * _law_sign(p, v2, _phase_code(p, 2))
        - p.car_damping * v2
    )


class Statics(eqx.Module):
    """The steady state at t = 0 (model.md, "Initial state").

    Attributes:
        delta1, delta2: static wire elongations δ1, δ2, m.
        tension1, tension2: wire tensions T1(0), T2(0), N.
        torque: holding/driving motor torque M(0), N m.
    """

    delta1: Array
    delta2: Array
    tension1: Array
    tension2: Array
    torque: Array


def initial_statics(p: FunicularParams, v0) -> Statics:
    """Static elongations, tensions and torque for steady motion at speed ``v0`` (m/s).

    Every body moves at ``v0`` with zero acceleration. A non-positive tension means a
    slack wire before anything happens; :func:`difffun.check_scenario` rejects that.
    """
    zero = jnp.zeros_like(jnp.asarray(v0, dtype=float))
    m1, m2 = car_masses(p, zero, zero)
    k1, k2 = stiffnesses(p, zero, zero)
    t1 = -_resistance_1(p, zero, v0, m1)
    t2 = _resistance_2(p, zero, v0, m2)
    # With tension-only wires the force is Φ(linear tension): invert Φ so that the
    # initial state is exactly steady.
    return Statics(
        delta1=linear_tension_for(p, t1) / k1,
        delta2=linear_tension_for(p, t2) / k2,
        tension1=t1,
        tension2=t2,
        torque=p.capstan_radius * (t1 - t2),
    )


def one_sided(p: FunicularParams, t):
    """Φ(T) = ½(T + √(T² + ε²)): the smooth positive part of a linear tension T (N),
    ε = ``slack_force_scale``. Φ > 0 always; Φ(T) − T = ε²/(4T) + O(ε⁴/T³) for T ≫ ε."""
    return 0.5 * (t + jnp.sqrt(t * t + p.slack_force_scale**2))


def tension_floor(p: FunicularParams):
    """The least wire force (N) :func:`linear_tension_for` inverts: ε/4 for
    tension-only wires (Φ⁻¹ has a pole at 0), −inf otherwise. A planner whose law
    needs less is reported (``Solution.law_followed``), not trusted."""
    if not p.tension_only:
        return -jnp.inf
    return 0.25 * p.slack_force_scale


def linear_tension_for(p: FunicularParams, t):
    """The linear tension whose wire force is ``t`` (N): Φ⁻¹(t) = t − ε²/(4t) for
    tension-only wires (defined for t > 0), ``t`` itself otherwise. Below
    :func:`tension_floor` the floor's value is used; the planner flags that."""
    if not p.tension_only:
        return t
    safe = jnp.maximum(t, tension_floor(p))
    return safe - p.slack_force_scale**2 / (4 * safe)


def linear_tensions(p: FunicularParams, st: Statics, s, vs, x1, v1, x2, v2):
    """model.md's linear (Kelvin-Voigt) wire tensions, N; negative means pushing."""
    k1, k2 = stiffnesses(p, x1, x2)
    t1 = k1 * (s - x1 + st.delta1) + p.wire_damping * (vs - v1)
    t2 = k2 * (x2 - s + st.delta2) + p.wire_damping * (v2 - vs)
    return t1, t2


def tensions(p: FunicularParams, st: Statics, s, vs, x1, v1, x2, v2):
    """Wire forces T1, T2 (N, positive = pulling); s = RΘ and vs = RΘ̇ in m, m/s.

    model.md's linear law, or with ``tension_only`` its smooth positive part
    :func:`one_sided`, so that a wire never pushes.
    """
    t1, t2 = linear_tensions(p, st, s, vs, x1, v1, x2, v2)
    if p.tension_only:
        return one_sided(p, t1), one_sided(p, t2)
    return t1, t2


def car_forces(p: FunicularParams, st: Statics, s, vs, x1, v1, x2, v2):
    """Every force on each car but friction (wire, gravity, damping), the normal
    forces, and the tensions, N: ``(f1, f2, n1, n2, t1, t2)``."""
    m1, m2 = car_masses(p, x1, x2)
    t1, t2 = tensions(p, st, s, vs, x1, v1, x2, v2)
    n1, n2 = normal_forces(p, x1, x2, m1, m2)
    f1 = t1 + _load_1(p, x1, v1, m1)
    f2 = -t2 + _load_2(p, x2, v2, m2)
    return f1, f2, n1, n2, t1, t2


def car_accelerations(p: FunicularParams, st: Statics, s, vs, x1, v1, x2, v2):
    """Car accelerations (m/s²) and wire tensions (N) for a given capstan state."""
    m1, m2 = car_masses(p, x1, x2)
    if p.friction_phase is None:
        t1, t2 = tensions(p, st, s, vs, x1, v1, x2, v2)
        a1 = (t1 + _resistance_1(p, x1, v1, m1)) / m1
        a2 = (-t2 + _resistance_2(p, x2, v2, m2)) / m2
        return a1, a2, t1, t2
    f1, f2, n1, n2, t1, t2 = car_forces(p, st, s, vs, x1, v1, x2, v2)
    r1, r2 = frictions(p, v1, v2, n1, n2, f1, f2)
    return (f1 + r1) / m1, (f2 + r2) / m2, t1, t2


def required_tension_1(p: FunicularParams, x1, v1, a1):
    """T1 that makes car 1 follow (x1, v1, a1): m1·a1 + m1 g sinα + friction + σc v1."""
    m1, _ = car_masses(p, x1, jnp.zeros_like(x1))
    return m1 * a1 - _resistance_1(p, x1, v1, m1)


def required_tension_2(p: FunicularParams, x2, v2, a2):
    """T2 that makes car 2 follow (x2, v2, a2): −m2·a2 + m2 g sinα − friction − σc v2."""
    _, m2 = car_masses(p, jnp.zeros_like(x2), x2)
    return -m2 * a2 + _resistance_2(p, x2, v2, m2)


def motor_torque(p: FunicularParams, theta_acc, t1, t2):
    """M = I·Θ̈ + R·(T1 − T2), N m, with Θ̈ in rad/s²."""
    return capstan_inertia(p) * theta_acc + p.capstan_radius * (t1 - t2)


def energies(p: FunicularParams, st: Statics, s, vs, x1, v1, x2, v2):
    """Kinetic, gravitational (from t = 0) and elastic energy, J (model.md)."""
    m1, m2 = car_masses(p, x1, x2)
    k1, k2 = stiffnesses(p, x1, x2)
    omega = vs / p.capstan_radius
    e1 = s - x1 + st.delta1
    e2 = x2 - s + st.delta2
    h1, h2 = heights(p, x1, x2)
    kinetic = 0.5 * m1 * v1**2 + 0.5 * m2 * v2**2 + 0.5 * capstan_inertia(p) * omega**2
    gravitational = m1 * p.gravity * h1 + m2 * p.gravity * h2
    elastic = 0.5 * k1 * e1**2 + 0.5 * k2 * e2**2
    if p.tension_only:
        # The one-sided law has no separate potential: its stored and dissipated
        # energy are audited together as the wire work (see powers()).
        elastic = jnp.zeros_like(elastic)
    return kinetic, gravitational, elastic


def powers(p: FunicularParams, st: Statics, s, vs, x1, v1, x2, v2):
    """Dissipated power P_d, stiffness-variation power P_k and mass-transfer power, W.

    With these, M·Θ̇ = d/dt(E_k + E_g + E_e) + P_d − P_k + P_m (model.md), where
    P_m = −Σ(½ ṁ_i ẋ_i² + ṁ_i g h_i) vanishes for ρ = 0.
    """
    terms = power_terms(p, st, s, vs, x1, v1, x2, v2)
    dissipation = terms["wire_damping"] + terms["car_damping"] + terms["friction"]
    return dissipation, terms["stiffness_variation"], terms["mass_transfer"]


def power_terms(p: FunicularParams, st: Statics, s, vs, x1, v1, x2, v2) -> dict:
    """Every non-storage term of the power balance, W (model.md, drive.md).

    ``wire_damping``, ``car_damping``, ``friction`` (dissipation, ≥ 0),
    ``stiffness_variation`` (P_k), ``mass_transfer`` (P_m) and ``wire_work``: the power
    Σ T_i·ė_i that a tension-only wire absorbs (stored and dissipated together; 0 for
    the linear law, whose terms are split into E_e, σw·ė² and P_k). Then
    M·Θ̇ = d/dt(E_k + E_g + E_e) + wire_damping + car_damping + friction − P_k + P_m
    + wire_work.
    """
    l1, l2 = free_lengths(p, x1, x2)
    m1, m2 = car_masses(p, x1, x2)
    ea = p.wire_modulus * p.wire_area
    e1 = s - x1 + st.delta1
    e2 = x2 - s + st.delta2
    de1 = vs - v1
    de2 = v2 - vs
    g = p.gravity
    a1, a2 = slope_angles(p, x1, x2)
    wire_damping = p.wire_damping * (de1**2 + de2**2)
    car_damping = p.car_damping * (v1**2 + v2**2)
    # −friction·v; in a stick-slip phase a stuck car (v = 0) dissipates nothing.
    c1, c2 = _phase_code(p, 1), _phase_code(p, 2)
    friction = (
        p.rolling_friction
        * g
        * (
            m1 * jnp.cos(a1) * v1 * _sliding_sign(p, v1, c1)
            + m2 * jnp.cos(a2) * v2 * _sliding_sign(p, v2, c2)
        )
    )
    dk1 = ea * v1 / l1**2
    dk2 = -ea * v2 / l2**2
    stiffness_variation = 0.5 * (dk1 * e1**2 + dk2 * e2**2)
    dm1 = -p.wire_mass_per_length * v1 / 2
    dm2 = p.wire_mass_per_length * v2 / 2
    h1, h2 = heights(p, x1, x2)
    mass_transfer = -(0.5 * dm1 * v1**2 + dm1 * g * h1 + 0.5 * dm2 * v2**2 + dm2 * g * h2)
    zero = jnp.zeros_like(wire_damping)
    wire_work = zero
    if p.tension_only:
        t1, t2 = tensions(p, st, s, vs, x1, v1, x2, v2)
        wire_work = t1 * de1 + t2 * de2
        wire_damping = zero
        stiffness_variation = zero
    return {
        "wire_damping": wire_damping,
        "car_damping": car_damping,
        "friction": friction,
        "stiffness_variation": stiffness_variation,
        "mass_transfer": mass_transfer,
        "wire_work": wire_work,
    }
