"""Motor, gearbox and gear mesh between the motor and the capstan (drive.md, issue 7).

Sign and side conventions: M is the torque on the capstan shaft (model.md's motor
torque, N m) and Θ̇ the capstan speed (rad/s). The motor turns at ω_m = i·Θ̇. While power
flows to the capstan (M·Θ̇ > 0) the motor supplies M_m = M / (i·η); while it flows back
(braking, regeneration) M_m = M·η / i. The gear loss is P_m − M·Θ̇ ≥ 0 either way.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array

from .._errors import DifffunInputError, _is_concrete, check

__all__ = ["Gearbox", "GearMesh", "MotorLimits", "mesh_forces"]


def _f64(x):
    return jnp.asarray(x, dtype=float)


class Gearbox(eqx.Module):
    """A gearbox of ratio i and efficiency η, with the motor's and the gears' inertias.

    Attributes:
        ratio: i = motor speed / capstan speed (> 0).
        efficiency: η in (0, 1].
        motor_inertia: rotor inertia J_m on the motor shaft, kg m².
        gear_inertia: inertia of the gears on the motor shaft (pinion, coupling,
            brake disc), kg m²; reflected to the capstan by i² as the rotor.
        wheel_inertia: inertia of the gears on the capstan shaft, kg m² (added as is).

    ``reflected_inertia`` = i²·(J_m + J_gear) + J_wheel is what the capstan sees on top
    of its own I (drive.md, I_drive = I_c + i²·J_motor + ...).
    """

    ratio: Array = eqx.field(converter=_f64, default=1.0)
    efficiency: Array = eqx.field(converter=_f64, default=1.0)
    motor_inertia: Array = eqx.field(converter=_f64, default=0.0)
    gear_inertia: Array = eqx.field(converter=_f64, default=0.0)
    wheel_inertia: Array = eqx.field(converter=_f64, default=0.0)

    def __check_init__(self):
        if _is_concrete(self):
            if not (float(self.ratio) > 0):
                raise DifffunInputError("gearbox ratio must be > 0 (motor speed / capstan speed)")
            if not (0 < float(self.efficiency) <= 1):
                raise DifffunInputError(
                    "gearbox efficiency must be in (0, 1]; give a fraction, not a percentage"
                )
            for name in ("motor_inertia", "gear_inertia", "wheel_inertia"):
                if not (float(getattr(self, name)) >= 0):
                    raise DifffunInputError(f"gearbox {name} must be >= 0 kg m^2")

    def validated(self) -> Gearbox:
        ratio = check(self.ratio, ~(self.ratio > 0), "gearbox ratio must be > 0")
        eta = check(
            self.efficiency,
            ~((self.efficiency > 0) & (self.efficiency <= 1)),
            "gearbox efficiency must be in (0, 1]",
        )
        return Gearbox(ratio, eta, self.motor_inertia, self.gear_inertia, self.wheel_inertia)

    @property
    def reflected_inertia(self):
        """Inertia the capstan sees from the drive, kg m²."""
        return self.ratio**2 * (self.motor_inertia + self.gear_inertia) + self.wheel_inertia

    def motor_speed(self, capstan_speed):
        """ω_m = i·Θ̇, rad/s."""
        return self.ratio * capstan_speed

    def motor_torque(self, torque, capstan_speed):
        """M_m (N m at the motor) for the capstan-shaft torque M and speed Θ̇.

        Driving (M·Θ̇ > 0): M/(i·η); regenerating: M·η/i. At M·Θ̇ = 0 both agree only
        for η = 1; the driving form is used.
        """
        driving = torque * capstan_speed >= 0
        return jnp.where(
            driving,
            torque / (self.ratio * self.efficiency),
            torque * self.efficiency / self.ratio,
        )

    def motor_power(self, torque, capstan_speed):
        """P_m = M_m·ω_m, W (positive: drawn from the supply)."""
        return self.motor_torque(torque, capstan_speed) * self.motor_speed(capstan_speed)

    def gear_loss(self, torque, capstan_speed):
        """P_m − M·Θ̇ ≥ 0, W."""
        return self.motor_power(torque, capstan_speed) - torque * capstan_speed

    def capstan_torque(self, motor_torque, capstan_speed):
        """Inverse of :meth:`motor_torque`: M from M_m (the direction of power flow is
        the sign of M_m·Θ̇, the same as that of M·Θ̇)."""
        driving = motor_torque * capstan_speed >= 0
        return jnp.where(
            driving,
            motor_torque * self.ratio * self.efficiency,
            motor_torque * self.ratio / self.efficiency,
        )


class GearMesh(eqx.Module):
    """A spur or helical gear mesh (drive.md): pitch radius r_p = m·z/2.

    Attributes:
        module: m, m (the transverse module; 0.02 for a 20 mm module).
        teeth: z.
        pressure_angle: φ, rad (20° = 0.349 rad is usual).
        helix_angle: ψ, rad (0 for a spur gear).
    """

    module: Array = eqx.field(converter=_f64, default=0.02)
    teeth: Array = eqx.field(converter=_f64, default=80.0)
    pressure_angle: Array = eqx.field(converter=_f64, default=math.radians(20.0))
    helix_angle: Array = eqx.field(converter=_f64, default=0.0)

    def __check_init__(self):
        if _is_concrete(self):
            if not (float(self.module) > 0 and float(self.teeth) > 0):
                raise DifffunInputError("gear mesh module (m) and teeth must be > 0")
            if not (0 <= float(self.pressure_angle) < math.pi / 2):
                raise DifffunInputError("gear mesh pressure_angle must be in [0, pi/2) rad")
            if not (abs(float(self.helix_angle)) < math.pi / 2):
                raise DifffunInputError("gear mesh helix_angle must be in (-pi/2, pi/2) rad")

    @property
    def pitch_radius(self):
        return self.module * self.teeth / 2


def mesh_forces(mesh: GearMesh, torque):
    """Tangential, radial and axial mesh forces (N) for the torque (N m) on this gear:
    F_t = torque / r_p, F_r = F_t·tan φ, F_a = F_t·tan ψ (drive.md)."""
    ft = torque / mesh.pitch_radius
    return ft, ft * jnp.tan(mesh.pressure_angle), ft * jnp.tan(mesh.helix_angle)


class MotorLimits(eqx.Module):
    """Torque and power limits of the motor, applied as a smooth saturation.

    ``saturate(M_m, ω_m)`` = M_m·(1 + |M_m/L|ⁿ)^(−1/n) with the limit
    L(ω_m) = (M_max^−n + (|ω_m|/P_max)ⁿ)^(−1/n), a smooth min of the torque limit and the
    power hyperbola. It is within 0.05% of M_m below half the limit, never exceeds L,
    and is smooth, so gradients pass through a saturated drive.

    Attributes:
        max_torque: M_max at the motor shaft, N m.
        max_power: P_max, W (``inf`` for none).
        sharpness: n (8 by default).
    """

    max_torque: Array = eqx.field(converter=_f64, default=jnp.inf)
    max_power: Array = eqx.field(converter=_f64, default=jnp.inf)
    sharpness: float = eqx.field(static=True, default=8.0)

    def __check_init__(self):
        if _is_concrete((self.max_torque, self.max_power)):
            if not (float(self.max_torque) > 0 and float(self.max_power) > 0):
                raise DifffunInputError(
                    "motor limits: max_torque (N m at the motor shaft) and max_power (W) "
                    "must be > 0; use inf for no limit"
                )
        if not self.sharpness >= 1:
            raise DifffunInputError("motor limits: sharpness must be >= 1")

    def limit(self, motor_speed):
        n = self.sharpness
        inv = (1.0 / self.max_torque) ** n + (jnp.abs(motor_speed) / self.max_power) ** n
        return inv ** (-1.0 / n)

    def saturate(self, motor_torque, motor_speed):
        n = self.sharpness
        lim = self.limit(motor_speed)
        return motor_torque * (1.0 + jnp.abs(motor_torque / lim) ** n) ** (-1.0 / n)
