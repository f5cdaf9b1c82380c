"""The result of a simulation: every signal of model.md, sampled, plus diagnostics."""

from __future__ import annotations

from typing import Any

import equinox as eqx
import numpy as np
from jaxtyping import Array

from .._errors import RESULTS
from .._io import write_table
from .._laws import TabulatedLaw
from .._objectives import has_stopped, metrics
from .._plant.model import capstan_inertia
from .._plant.params import FunicularParams

__all__ = ["Solution", "COLUMNS"]

COLUMNS: tuple[str, ...] = (
    "t",
    "capstan_angle",
    "capstan_speed",
    "capstan_acceleration",
    "car1_position",
    "car1_speed",
    "car1_acceleration",
    "car2_position",
    "car2_speed",
    "car2_acceleration",
    "wire1_tension",
    "wire2_tension",
    "motor_torque",
)
"""Column names of every trajectory file, in order (time s, positions m, speeds m/s,
accelerations m/s², tensions N, torque N·m; see :data:`COLUMN_UNITS`)."""

COLUMN_UNITS: dict[str, str] = {
    "t": "s",
    "capstan_angle": "rad",
    "capstan_speed": "rad/s",
    "capstan_acceleration": "rad/s^2",
    "car1_position": "m",
    "car1_speed": "m/s",
    "car1_acceleration": "m/s^2",
    "car2_position": "m",
    "car2_speed": "m/s",
    "car2_acceleration": "m/s^2",
    "wire1_tension": "N",
    "wire2_tension": "N",
    "motor_torque": "N m",
}
"""Unit of every trajectory column of :data:`COLUMNS` (SI)."""


class Solution(eqx.Module):
    """A simulated run, sampled at the times ``t``.

    Every column of model.md is an attribute of the same name (SI units; capstan
    quantities are angular: rad, rad/s, rad/s²). Under ``vmap`` every array gains a
    leading batch axis.

    Besides the columns:

    Attributes:
        car1_jerk, car2_jerk: exact time derivative of the car accelerations (m/s³),
            the regular part (a step in acceleration is not sampled as a Dirac).
        end_time: when the law's manoeuvre is over, s.
        impulse_times: the drive's breakpoints, s.
        torque_impulses: ∫M dt concentrated at each breakpoint, N m s: I·ΔΘ̇ where the
            capstan speed jumps (the planner with a law whose acceleration steps), 0
            elsewhere. ``motor_torque`` holds the regular part only.
        energy: ``None`` unless run with ``audit=True``; then a dict of arrays over
            ``t``: ``kinetic``, ``gravitational``, ``elastic`` (J), and the cumulative
            ``input`` (∫MΘ̇ dt plus the work of the impulses after t = 0; every
            sample at t = 0 is the right limit 0+), ``dissipated`` (∫P_d),
            ``stiffness_variation`` (∫P_k) and ``mass_transfer`` (∫P_m), J.
        result: the :class:`~difffun.RESULTS` member of the solve (check :attr:`ok`;
            ``df.RESULTS[sol.result]`` is its message).
        num_steps: accepted solver steps.
        params: the parameters of the run; initial_speed: v0, m/s.
        slack: for tension-only wires (``params.tension_only``), the
            :class:`~difffun.SlackIntervals` located with ``diffrax.Event``; else None.
        law_followed: False where the planner's law needed a wire force below the
            tension-only floor at some sample (the wire would have to push; the car
            then does not follow the law there, though the imposed columns show the
            law). Always True for linear wires and the other drives.
        friction_events: with ``friction_model = "stick_slip"``, the
            :class:`~difffun.FrictionEvents` (every stick and breakaway: time, phases,
            acceleration step); else None.
    """

    t: Array
    capstan_angle: Array
    capstan_speed: Array
    capstan_acceleration: Array
    car1_position: Array
    car1_speed: Array
    car1_acceleration: Array
    car2_position: Array
    car2_speed: Array
    car2_acceleration: Array
    wire1_tension: Array
    wire2_tension: Array
    motor_torque: Array
    car1_jerk: Array
    car2_jerk: Array
    end_time: Array
    impulse_times: Array
    torque_impulses: Array
    energy: dict | None
    result: RESULTS
    num_steps: Array
    params: FunicularParams
    initial_speed: Array
    slack: Any = None
    law_followed: Array = True
    friction_events: Any = None

    @property
    def ok(self):
        """True where the solver reached the end of the run (per batch member)."""
        return self.result == RESULTS.successful

    @property
    def car1_stopped(self):
        """True where car 1 has stopped by the end of the run: its law ended by the
        last sample and it moves slower than ``difffun.objectives.STOP_SPEED`` there.
        Where False, the stop metrics of car 1 are NaN."""
        return has_stopped(self.t[..., -1], self.end_time, self.car1_speed[..., -1])

    @property
    def car2_stopped(self):
        """As :attr:`car1_stopped`, for car 2."""
        return has_stopped(self.t[..., -1], self.end_time, self.car2_speed[..., -1])

    @property
    def capstan_rim_position(self):
        """RΘ, m (what a law imposed on the capstan describes)."""
        return self.capstan_angle * self.params.capstan_radius

    def capstan_law(self):
        """The capstan rim motion RΘ(t) of this run as a :class:`~difffun.TabulatedLaw`.

        Feeding it to :func:`~difffun.simulate` replays the run with prescribed capstan
        kinematics (the planner's round trip). Speed jumps at the breakpoints (from the
        torque impulses) are encoded as repeated times, so the breakpoints must fall on
        samples: choose ``dt_save`` accordingly. Single runs only (not a batch).
        """

        t = np.asarray(self.t, dtype=float)
        if t.ndim != 1:
            raise ValueError("capstan_law needs a single run, not a batch; index it first")
        R = float(self.params.capstan_radius)
        s = np.asarray(self.capstan_angle) * R
        v = np.asarray(self.capstan_speed) * R
        dv = np.asarray(self.torque_impulses) * R / float(capstan_inertia(self.params))
        tt, ss, vv = list(t), list(s), list(v)
        inserts = []
        for tb, jump in zip(np.asarray(self.impulse_times), dv, strict=True):
            if abs(jump) < 1e-12 or tb >= t[-1]:
                continue
            i = int(np.argmin(np.abs(t - tb)))
            if abs(t[i] - tb) > 1e-9 * max(1.0, abs(tb)):
                raise ValueError(
                    f"the capstan speed jumps at t = {tb:.9g} s, which is not a sample "
                    "time; run with a dt_save (s) that divides it"
                )
            inserts.append((i, v[i] - jump))
        for i, left in sorted(inserts, reverse=True):
            tt.insert(i, t[i])
            ss.insert(i, s[i])
            vv.insert(i, left)
        return TabulatedLaw(np.array(tt), np.array(ss), np.array(vv))

    def columns(self) -> dict[str, np.ndarray]:
        """The model.md columns as NumPy arrays, in file order."""
        return {name: np.asarray(getattr(self, name)) for name in COLUMNS}

    def metrics(self) -> dict[str, float]:
        """The core metrics (see :func:`difffun.metrics`) as plain floats."""

        return {k: float(v) for k, v in metrics(self).items()}

    def to_csv(self, path) -> None:
        """Write the columns to ``path`` atomically, SI units, in the format of the
        extension: CSV with a header (and its units file ``X.units.json`` beside it),
        MATLAB ``.mat`` (one variable per column, plus ``units``) or ``.parquet``
        (optional ``pyarrow``; units in the column metadata). :func:`difffun.read_log`
        reads all three."""
        cols = self.columns()
        if cols["t"].ndim != 1:
            raise ValueError("to_csv needs a single run, not a batch; index it first")
        write_table(path, cols, COLUMN_UNITS)
