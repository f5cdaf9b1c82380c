"""The crane with an elastic cable: a spring-damper in series with the winch.

The cable length l becomes a fourth coordinate, q = (θ, x, φ, l). The drum pays out the
unstretched length L = l0 + r φ; the cable stretches by e = l − L and pulls with the
funicular's wire law (``shared/design/model.md``: stiffness k = E·A / l on the free
length, viscous damping σ on the stretch rate):

    T = (E·A / l) · e + σ · ė,     ė = l̇ − r φ̇.

The mechanical part is port-Hamiltonian with H = ½ pᵀ M_e(q)⁻¹ p − m g l cos θ,
where the massless cable leaves the drum with its own inertia I_p. The cable acts as the
generalised force Q = −T ∂e/∂q = (0, 0, r T, −T), so

    q̇ = ∂H/∂p,   ṗ = −∂H/∂q + G_e u + Q,   G_e = [[0, 0], [1, 0], [0, 1], [0, 0]].

With the elastic energy E_e = ½ k e², the power balance is (as in model.md, with P_k the
stiffness-variation power that a length-dependent k brings)

    d/dt (H + E_e) = uᵀ (ẋ, φ̇) − σ ė² + ½ k̇ e²,   k̇ = −E·A l̇ / l².

The controller is the rigid-cable IDA-PBC, fed the measured (θ, x, φ) and (θ̇, ẋ, φ̇): it
believes l = l0 + r φ. As E·A → ∞ the model tends to the rigid one (the difference is
first order in 1/E·A).

Where the rigid-cable gains stop working (``experiments/crane_study.py``, σ = 20 N s/m,
default gains, the slides' runs, crane.md's criteria after 20 s): the controller still
brings the drum to φ*, so the payload hangs lower by the static stretch
l* m g / (E·A − m g). The criteria fail below E·A ≈ 6.9 kN for runs 1-2 (m = 1 kg) and
≈ 13.8 kN for run 3 (m = 2 kg), exactly where that stretch reaches 1 mm. Swing and cart
keep converging (|θ| < 0.1°, |x − x*| < 1 mm) down to E·A ≈ 38 N, 50 N and 116 N for
runs 1, 2 and 3, and the tension stays positive throughout; below that the cable mode
is too soft for the 20 s horizon.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._control import target_configuration
from ._params import CraneParams, _f64, _nonnegative, _positive

__all__ = [
    "ElasticCable",
    "elastic_cable",
    "ELASTIC_INPUT_MATRIX",
    "elastic_mass_matrix",
    "elastic_velocities",
    "elastic_hamiltonian",
    "cable_stretch",
    "wire_tension",
    "elastic_dynamics",
    "elastic_energy",
    "static_stretch_state",
    "elastic_desired_energy",
]

#: G_e: the inputs (F_x, τ) act on x and φ; θ and l are unactuated.
ELASTIC_INPUT_MATRIX = jnp.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])


class ElasticCable(eqx.Module):
    """Cable elasticity, the funicular's wire law.

    Attributes:
        axial_stiffness: E·A, N (a 2 mm steel rope: ≈ 3e5 N). The default 1e5 N.
        damping: σ, viscous damping of the stretch rate, N s/m. The default 20 N s/m.
    """

    axial_stiffness: Float[Array, ...] = eqx.field(converter=_f64, default=1e5)
    damping: Float[Array, ...] = eqx.field(converter=_f64, default=20.0)

    def to_dict(self) -> dict[str, float]:
        """Plain floats (for JSON)."""
        return {
            "axial_stiffness": float(self.axial_stiffness),
            "damping": float(self.damping),
        }

    def validate(self) -> ElasticCable:
        """Check E·A > 0 N and σ >= 0 N s/m."""
        return ElasticCable(
            axial_stiffness=_positive(
                self.axial_stiffness,
                "axial_stiffness",
                "N",
                "E*A is Young's modulus (Pa) times the metallic area (m^2)",
            ),
            damping=_nonnegative(self.damping, "damping", "N s/m"),
        )


def elastic_cable(axial_stiffness=1e5, damping=20.0) -> ElasticCable:
    """Validated :class:`ElasticCable` (E·A in N, σ in N s/m)."""
    return ElasticCable(axial_stiffness=axial_stiffness, damping=damping).validate()


def elastic_mass_matrix(params: CraneParams, q):
    """M_e(q) in (θ, x, φ, l): cart, payload on a free cable, and the drum alone."""
    theta, length = q[0], q[3]
    m = params.payload_mass
    c, s = jnp.cos(theta), jnp.sin(theta)
    z = jnp.zeros_like(c)
    return jnp.array(
        [
            [m * length**2, m * length * c, z, z],
            [m * length * c, params.cart_mass + m + z, z, m * s],
            [z, z, params.drum_inertia + z, z],
            [z, m * s, z, m + z],
        ]
    )


def elastic_velocities(params: CraneParams, q, p):
    """q̇ = M_e(q)⁻¹ p: (θ̇ rad/s, ẋ m/s, φ̇ rad/s, l̇ m/s)."""
    return jnp.linalg.solve(elastic_mass_matrix(params, q), p)


def elastic_hamiltonian(params: CraneParams, q, p):
    """H = ½ pᵀ M_e⁻¹ p − m g l cos θ, J (the elastic energy is the cable's port)."""
    gravity = -params.payload_mass * params.gravity * q[3] * jnp.cos(q[0])
    return 0.5 * p @ jnp.linalg.solve(elastic_mass_matrix(params, q), p) + gravity


def cable_stretch(params: CraneParams, q, qdot):
    """(e m, ė m/s): e = l − (l0 + r φ), ė = l̇ − r φ̇."""
    r = params.drum_radius
    return q[3] - params.reference_length - r * q[2], qdot[3] - r * qdot[2]


def wire_tension(cable: ElasticCable, length, stretch, stretch_rate):
    """T = (E·A / l)·e + σ·ė, N: the funicular's wire law (model.md)."""
    return cable.axial_stiffness / length * stretch + cable.damping * stretch_rate


def elastic_dynamics(params: CraneParams, cable: ElasticCable, q, p, u):
    """(q̇, ṗ, T): Hamilton's equations of :func:`elastic_hamiltonian` plus the cable.

    Returns the tension T (N) too, since it is computed on the way.
    """
    dh_dq, dh_dp = jax.grad(elastic_hamiltonian, argnums=(1, 2))(params, q, p)
    qdot = dh_dp
    e, de = cable_stretch(params, q, qdot)
    tension = wire_tension(cable, q[3], e, de)
    r = params.drum_radius
    force = jnp.stack([0.0 * tension, 0.0 * tension, r * tension, -tension])
    return qdot, -dh_dq + ELASTIC_INPUT_MATRIX @ u + force, tension


def elastic_energy(cable: ElasticCable, params: CraneParams, q):
    """E_e = ½ (E·A / l) e², J."""
    e, _ = cable_stretch(params, q, jnp.zeros_like(q))
    return 0.5 * cable.axial_stiffness / q[3] * e**2


def static_stretch_state(params: CraneParams, cable: ElasticCable, initial, rates):
    """Initial (q, q̇) of the elastic model with the cable statically stretched.

    The payload hangs at the given length l (``initial`` = (θ, x, l)); the cable carries
    the quasi-static tension T0 = m (g cos θ + l θ̇²), so the drum has paid out
    L = l (1 − T0/(E·A)) and φ = (L − l0)/r. The rates are (θ̇, ẋ, l̇) with φ̇ = l̇/r.
    """
    theta, x, length = initial[0], initial[1], initial[2]
    m = params.payload_mass
    t0 = m * (params.gravity * jnp.cos(theta) + length * rates[0] ** 2)
    unstretched = length * (1 - t0 / cable.axial_stiffness)
    phi = (unstretched - params.reference_length) / params.drum_radius
    q = jnp.stack([theta, x, phi, length])
    qdot = jnp.stack([rates[0], rates[1], rates[2] / params.drum_radius, rates[2]])
    return q, qdot


def elastic_desired_energy(
    params: CraneParams, cable: ElasticCable, gains, target, q, p
):
    """The closed-loop storage function of the rigid-cable controller, elastic crane.

    H_d,e = H + E_e + m g L + ½ K_x (x − x*)² + ½ K_φ (φ − φ*)², J, with L = l0 + r φ.
    The controller's u_es = −∂/∂(x, φ) [m g L + ½ K_x (x − x*)² + ½ K_φ (φ − φ*)²], so
    dH_d,e/dt = −q̇_aᵀ K_v q̇_a − σ ė² + ½ k̇ e². With e = 0 this is the rigid H_d.
    """
    q_star = target_configuration(params, target)
    unstretched = params.reference_length + params.drum_radius * q[2]
    return (
        elastic_hamiltonian(params, q, p)
        + elastic_energy(cable, params, q)
        + params.payload_mass * params.gravity * unstretched
        + 0.5 * gains.K_x * (q[1] - q_star[1]) ** 2
        + 0.5 * gains.K_phi * (q[2] - q_star[2]) ** 2
    )
