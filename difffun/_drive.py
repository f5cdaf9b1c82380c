"""The drive-train job: a scenario's ideal run and, optionally, a closed loop that
replaces the ideal drive, each with its power audit (``difffun drive``, issue 7)."""

from __future__ import annotations

import dataclasses

import numpy as np

from ._engine.audit import Audit, audit
from ._engine.closed_loop import ClosedLoop, EnergyShapingStop, SpeedPI
from ._engine.simulate import simulate
from ._engine.solution import Solution
from ._plant.drivetrain import MotorLimits
from ._scenario import DriveSetup, Scenario, check_controller

__all__ = ["DriveRun", "run_drive", "MOTOR_MARGIN", "ENERGY_MIN_DURATION"]

#: The closed loops' default motor torque limit, as a multiple of the ideal run's peak
#: motor torque.
MOTOR_MARGIN = 1.2
#: The energy-shaping stop runs at least this long (s): it settles after the law's stop.
ENERGY_MIN_DURATION = 30.0


@dataclasses.dataclass(frozen=True)
class DriveRun:
    """What :func:`run_drive` computed.

    Attributes:
        controller: ``"ideal"``, ``"pi"`` or ``"energy"``.
        solution, audit: the run of that controller and its power audit.
        ideal, ideal_audit: the scenario's own (ideal) run and its audit.
        limits: the motor limits of a closed loop (None for ``"ideal"``).
        law: the closed loop's controller (None for ``"ideal"``).
    """

    controller: str
    solution: Solution
    audit: Audit
    ideal: Solution
    ideal_audit: Audit
    limits: MotorLimits | None
    law: object | None

    def tracking(self) -> dict:
        """The closed loop's tracking figures: ``speed_error`` (PI: max |Θ̇R − ideal|
        over max |ideal|, -) or ``stop_error`` (energy: car 1's final position minus
        the target, m); empty for the ideal drive."""
        sol = self.solution
        if self.controller == "pi":
            ref = np.asarray(self.ideal.capstan_speed)
            got = np.asarray(sol.capstan_speed)
            n = min(ref.shape[0], got.shape[0])
            return {"speed_error": float(np.max(np.abs(got[:n] - ref[:n]))
                                         / np.max(np.abs(ref)))}
        if self.controller == "energy":
            return {"stop_error": float(sol.car1_position[-1] - self.law.target)}
        return {}


def run_drive(scenario: Scenario, controller: str = "ideal",
              setup: DriveSetup = DriveSetup()) -> DriveRun:
    """Run ``scenario`` with its ideal drive and, for ``controller="pi"`` or
    ``"energy"``, with a closed loop in place of it, auditing both.

    ``"pi"`` tracks the ideal run's capstan speed with :class:`~difffun.SpeedPI`;
    ``"energy"`` stops car 1 with :class:`~difffun.EnergyShapingStop` at the ideal
    run's final position and stop time (gains from ``setup.gains`` override these),
    over at least :data:`ENERGY_MIN_DURATION` s. The closed loops' motor is limited to
    ``setup.max_torque`` (default :data:`MOTOR_MARGIN` × the ideal run's peak motor
    torque, N m) and ``setup.max_power`` (default none, W).
    """
    check_controller(controller)
    ideal = scenario.run(audit=True)
    kw = dict(mesh=setup.mesh, mesh_on=setup.mesh_on, breaking_load=setup.breaking_load)
    ideal_audit = audit(ideal, **kw)
    if controller == "ideal":
        return DriveRun(controller, ideal, ideal_audit, ideal, ideal_audit, None, None)
    max_torque = setup.max_torque
    if max_torque is None:
        max_torque = MOTOR_MARGIN * float(ideal_audit.summary["motor_peak_torque"])
    limits = MotorLimits(
        max_torque=max_torque,
        max_power=float("inf") if setup.max_power is None else setup.max_power)
    gains, duration = dict(setup.gains), scenario.duration
    if controller == "pi":
        law = SpeedPI(ideal.capstan_law(), **gains)
    else:
        gains.setdefault("target", float(ideal.car1_position[-1]))
        gains.setdefault("stop_time", float(ideal.end_time))
        law = EnergyShapingStop(**gains)
        duration = max(duration, ENERGY_MIN_DURATION)
    sol = simulate(scenario.params, scenario.initial_speed, ClosedLoop(law, limits),
                   duration=duration, options=scenario.options, audit=True)
    return DriveRun(controller, sol, audit(sol, **kw), ideal, ideal_audit, limits, law)
