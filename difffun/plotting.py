"""Figures (matplotlib, imported lazily, Agg backend)."""

from __future__ import annotations

import os
import tempfile

import numpy as np

__all__ = ["plot_solution", "save_figure"]


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path) -> None:
    """Save a figure atomically (temporary file + rename) and close it."""
    plt = _plt()
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=".tmp-", suffix=".png")
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=110, format="png")
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)


def plot_solution(sol, path, title: str = "") -> None:
    """The paper's figures for one run, as one PNG with six panels.

    Capstan law (RΘ, RΘ̇, RΘ̈); car 2's law (x2, ẋ2, ẍ2); car 1's displacement against
    RΘ; the wire forces; the capstan torque (impulses marked).
    """
    plt = _plt()
    t = np.asarray(sol.t)
    R = float(sol.params.capstan_radius)
    fig, ax = plt.subplots(3, 2, figsize=(11, 10), sharex=True)
    cap = [np.asarray(sol.capstan_angle) * R, np.asarray(sol.capstan_speed) * R,
           np.asarray(sol.capstan_acceleration) * R]
    car2 = [np.asarray(sol.car2_position), np.asarray(sol.car2_speed),
            np.asarray(sol.car2_acceleration)]
    a = ax[0, 0]
    for y, lab in zip(cap, ["RΘ [m]", "RΘ̇ [m/s]", "RΘ̈ [m/s²]"], strict=True):
        a.plot(t, y, label=lab)
    a.set_title("capstan law")
    a.legend(fontsize=8)
    a = ax[0, 1]
    for y, lab in zip(car2, ["x2 [m]", "ẋ2 [m/s]", "ẍ2 [m/s²]"], strict=True):
        a.plot(t, y, label=lab)
    a.set_title("car 2")
    a.legend(fontsize=8)
    a = ax[1, 0]
    a.plot(t, np.asarray(sol.car1_position), label="x1 [m]")
    a.plot(t, cap[0], "--", label="RΘ [m]")
    a.set_title("car 1 displacement vs capstan")
    a.legend(fontsize=8)
    a = ax[1, 1]
    a.plot(t, np.asarray(sol.car1_acceleration), label="ẍ1")
    a.plot(t, car2[2], label="ẍ2")
    a.set_title("car accelerations [m/s²]")
    a.legend(fontsize=8)
    a = ax[2, 0]
    a.plot(t, np.asarray(sol.wire1_tension) / 1e3, label="T1")
    a.plot(t, np.asarray(sol.wire2_tension) / 1e3, label="T2")
    a.axhline(0.0, color="k", lw=0.6)
    a.set_title("wire forces [kN]")
    a.legend(fontsize=8)
    a.set_xlabel("t [s]")
    a = ax[2, 1]
    a.plot(t, np.asarray(sol.motor_torque) / 1e3, label="M (regular part)")
    for tb, imp in zip(np.asarray(sol.impulse_times), np.asarray(sol.torque_impulses),
                       strict=True):
        if abs(imp) > 1e-6:
            a.axvline(tb, color="r", lw=0.8, ls=":")
            a.annotate(f"impulse {imp / 1e3:.2f} kN m s", (tb, 0), fontsize=7,
                       color="r", rotation=90, va="bottom")
    a.set_title("capstan torque [kN m]")
    a.set_xlabel("t [s]")
    a.legend(fontsize=8)
    for row in ax:
        for a in row:
            a.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)
