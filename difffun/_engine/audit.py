"""Energy and power audit of a run, and the drive engineer's summary (drive.md, issue 7).

:func:`audit` takes a :class:`~difffun.Solution` and returns every power term of the
balance at every sample, the integrated energies (from the solver, with
``audit=True``), the motor-side view through the gearbox, and the summary a drive
engineer sizes a machine with.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from .._objectives import power_balance
from .._plant import model
from .._plant.drivetrain import GearMesh, mesh_forces

__all__ = ["Audit", "audit", "ROPE_GRADE", "SUMMARY_UNITS"]

#: Tensile grade (Pa) behind the default breaking load: A·1770 N/mm² on the metallic
#: area, no spinning loss. Give the wire maker's minimum breaking force for sizing.
ROPE_GRADE = 1.77e9

SUMMARY_UNITS = {
    "motor_peak_torque": "N m",
    "motor_rms_torque": "N m",
    "capstan_peak_torque": "N m",
    "capstan_rms_torque": "N m",
    "peak_power": "W",
    "peak_regenerated_power": "W",
    "energy_drawn": "J",
    "energy_regenerated": "J",
    "gear_loss": "J",
    "mesh_peak_tangential_force": "N",
    "mesh_peak_radial_force": "N",
    "mesh_peak_axial_force": "N",
    "min_tension": "N",
    "min_tension_margin": "-",
    "max_tension": "N",
    "breaking_load": "N",
    "safety_factor": "-",
    "balance_relative_residual": "-",
}


class Audit(eqx.Module):
    """The power terms of a run over time, and the drive summary.

    Attributes:
        t: sample times, s.
        powers: dict of arrays over ``t``, W. ``input`` = M·Θ̇ at the capstan; the
            rates of stored energy ``kinetic_rate``, ``gravitational_rate`` and
            ``elastic_rate``; the dissipations ``wire_damping``, ``car_damping`` and
            ``friction``; ``stiffness_variation`` (P_k, enters with a minus sign),
            ``mass_transfer`` (P_m), ``wire_work`` (tension-only wires), ``gear_loss``
            and ``motor`` (P_motor = M·Θ̇ + gear loss); and ``residual`` = input −
            (rates + dissipations − P_k + P_m + wire_work), which is the instantaneous
            balance of model.md at each sample.
        energies: the integrated energies of ``Solution.energy`` (J), or None if the
            run was not made with ``audit=True``.
        motor_torque, motor_speed: at the motor shaft (through the gearbox), N m, rad/s.
        summary: dict of floats (see :data:`SUMMARY_UNITS`).
    """

    t: Array
    powers: dict
    energies: dict | None
    motor_torque: Array
    motor_speed: Array
    summary: dict


def _rates(p, st, sol):
    """Exact rates of change of E_k, E_g, E_e at the samples, W."""
    R = p.capstan_radius
    s = sol.capstan_angle * R
    vs = sol.capstan_speed * R
    x1, v1, a1 = sol.car1_position, sol.car1_speed, sol.car1_acceleration
    x2, v2, a2 = sol.car2_position, sol.car2_speed, sol.car2_acceleration
    m1, m2 = model.car_masses(p, x1, x2)
    rho = p.wire_mass_per_length
    dm1, dm2 = -rho * v1 / 2, rho * v2 / 2
    inertia = model.capstan_inertia(p)
    kinetic = (
        m1 * v1 * a1 + 0.5 * dm1 * v1**2 + m2 * v2 * a2 + 0.5 * dm2 * v2**2
        + inertia * sol.capstan_speed * sol.capstan_acceleration
    )
    h1, h2 = model.heights(p, x1, x2)
    al1, al2 = model.slope_angles(p, x1, x2)
    g = p.gravity
    gravitational = dm1 * g * h1 + m1 * g * jnp.sin(al1) * v1 + dm2 * g * h2 - m2 * g * jnp.sin(
        al2
    ) * v2
    k1, k2 = model.stiffnesses(p, x1, x2)
    l1, l2 = model.free_lengths(p, x1, x2)
    ea = p.wire_modulus * p.wire_area
    e1, e2 = s - x1 + st.delta1, x2 - s + st.delta2
    de1, de2 = vs - v1, v2 - vs
    elastic = 0.5 * (ea * v1 / l1**2) * e1**2 + k1 * e1 * de1 + 0.5 * (
        -ea * v2 / l2**2
    ) * e2**2 + k2 * e2 * de2
    if p.tension_only:
        elastic = jnp.zeros_like(elastic)
    return kinetic, gravitational, elastic


def audit(
    sol,
    *,
    mesh: GearMesh | None = None,
    mesh_on: str = "capstan",
    breaking_load=None,
) -> Audit:
    """Every power and energy term of a run, and the drive engineer's summary.

    Args:
        sol: a (single, unbatched) :class:`~difffun.Solution`; run with
            ``audit=True`` to also get the integrated energies and the integrated
            balance residual.
        mesh: a :class:`~difffun.GearMesh` whose forces to report, on the capstan
            shaft (``mesh_on="capstan"``, torque M) or the motor shaft (``"motor"``,
            torque M_m).
        breaking_load: the wires' minimum breaking force, N. Default: wire_area ×
            :data:`ROPE_GRADE` (an estimate; give the maker's figure for sizing).

    Returns:
        An :class:`Audit`. The summary gives peak and RMS motor torque (at the motor
        and at the capstan), peak power drawn and regenerated, energy drawn and
        regenerated at the motor, the gear loss, peak mesh forces, the minimum wire
        tension and its margin to slack (min T / the lower static tension), the
        maximum tension and the safety factor against the breaking load.
    """
    p = sol.params
    v0 = sol.initial_speed
    st = model.initial_statics(p, v0)
    R = p.capstan_radius
    omega = sol.capstan_speed
    torque = sol.motor_torque
    s = sol.capstan_angle * R
    vs = omega * R
    terms = model.power_terms(
        p, st, s, vs, sol.car1_position, sol.car1_speed, sol.car2_position, sol.car2_speed
    )
    kinetic, gravitational, elastic = _rates(p, st, sol)
    p_in = torque * omega
    gb = p.gearbox
    if gb is not None:
        m_motor = gb.motor_torque(torque, omega)
        w_motor = gb.motor_speed(omega)
        p_motor = gb.motor_power(torque, omega)
    else:
        m_motor, w_motor, p_motor = torque, omega, p_in
    residual = p_in - (
        kinetic + gravitational + elastic
        + terms["wire_damping"] + terms["car_damping"] + terms["friction"]
        - terms["stiffness_variation"] + terms["mass_transfer"] + terms["wire_work"]
    )
    powers = {
        "input": p_in,
        "kinetic_rate": kinetic,
        "gravitational_rate": gravitational,
        "elastic_rate": elastic,
        **terms,
        "gear_loss": p_motor - p_in,
        "motor": p_motor,
        "residual": residual,
    }
    t = np.asarray(sol.t)
    dt = np.diff(t)

    def integral(x):
        x = np.asarray(x)
        return float(np.sum(0.5 * (x[1:] + x[:-1]) * dt))

    e = sol.energy
    if e is not None:
        drawn = float(e["motor_drawn"][-1])
        regen = float(e["motor_regenerated"][-1])
        loss = float(e["gear_loss"][-1])
        balance = float(power_balance(sol)["relative_residual"])
    else:
        pm = np.asarray(p_motor)
        drawn, regen = integral(np.maximum(pm, 0)), integral(np.maximum(-pm, 0))
        loss = integral(np.asarray(p_motor - p_in))
        balance = float("nan")
    t1, t2 = np.asarray(sol.wire1_tension), np.asarray(sol.wire2_tension)
    min_t = float(min(t1.min(), t2.min()))
    max_t = float(max(t1.max(), t2.max()))
    static = float(min(st.tension1, st.tension2))
    brk = float(p.wire_area * ROPE_GRADE) if breaking_load is None else float(breaking_load)
    rms = lambda x: float(np.sqrt(np.mean(np.asarray(x) ** 2)))  # noqa: E731
    summary = {
        "motor_peak_torque": float(np.max(np.abs(np.asarray(m_motor)))),
        "motor_rms_torque": rms(m_motor),
        "capstan_peak_torque": float(np.max(np.abs(np.asarray(torque)))),
        "capstan_rms_torque": rms(torque),
        "peak_power": float(np.max(np.asarray(p_motor))),
        "peak_regenerated_power": float(np.max(-np.asarray(p_motor))),
        "energy_drawn": drawn,
        "energy_regenerated": regen,
        "gear_loss": loss,
        "min_tension": min_t,
        "min_tension_margin": min_t / static,
        "max_tension": max_t,
        "breaking_load": brk,
        "safety_factor": brk / max_t,
        "balance_relative_residual": balance,
    }
    if mesh is not None:
        on = m_motor if mesh_on == "motor" else torque
        ft, fr, fa = mesh_forces(mesh, jnp.abs(on))
        summary["mesh_peak_tangential_force"] = float(jnp.max(ft))
        summary["mesh_peak_radial_force"] = float(jnp.max(fr))
        summary["mesh_peak_axial_force"] = float(jnp.max(jnp.abs(fa)))
    return Audit(
        t=sol.t,
        powers=powers,
        energies=e,
        motor_torque=m_motor,
        motor_speed=w_motor,
        summary=summary,
    )
