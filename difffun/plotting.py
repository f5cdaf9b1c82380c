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


def plot_before_after(before, after, path, title: str = "") -> None:
    """Car accelerations, wire tensions and the imposed law: baseline vs tuned."""
    plt = _plt()
    fig, ax = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for sol, style, lab in ((before, "-", "baseline"), (after, "-", "tuned")):
        t = np.asarray(sol.t)
        ax[0, 0].plot(t, np.asarray(sol.car1_speed), style, label=lab)
        ax[0, 1].plot(t, np.asarray(sol.car2_acceleration), style, label=lab)
        ax[1, 0].plot(t, np.asarray(sol.car1_acceleration), style, label=lab)
        ax[1, 1].plot(t, np.asarray(sol.wire2_tension) / 1e3, style, label=f"T2 {lab}")
        ax[1, 1].plot(t, np.asarray(sol.wire1_tension) / 1e3, ":", label=f"T1 {lab}")
    ax[0, 0].set_title("car 1 speed [m/s] (the imposed law)")
    ax[0, 1].set_title("car 2 acceleration [m/s²]")
    ax[1, 0].set_title("car 1 acceleration [m/s²]")
    ax[1, 1].set_title("wire tensions [kN]")
    ax[1, 1].axhline(0.0, color="k", lw=0.6)
    for a in ax.flat:
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    ax[1, 0].set_xlabel("t [s]")
    ax[1, 1].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)


def plot_convergence(history: dict, path, title: str = "") -> None:
    """Objective and worst constraint violation against the optimiser step."""
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    ax[0].plot(history["step"], history["objective"])
    ax[0].set_title("objective (true, worst case)")
    ax[1].plot(history["step"], history["max_violation"])
    ax[1].axhline(0.0, color="k", lw=0.6)
    ax[1].set_title("max scaled constraint violation (≤ 0: feasible)")
    for a in ax:
        a.set_xlabel("step")
        a.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)
