"""Figures (matplotlib, imported lazily; Agg unless the caller uses pyplot)."""

from __future__ import annotations

import os
import sys
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

from ._engine.solution import COLUMN_UNITS
from ._io import atomic_write
from ._objectives import METRIC_UNITS

__all__ = ["plot_solution", "save_figure", "plot_audit", "plot_drive",
           "plot_before_after", "plot_convergence", "plot_identification",
           "plot_sweep", "plot_sweep_metric"]

# Every plot_* function returns its matplotlib Figure; with ``path`` it is also saved
# (atomically, in the format of the path's extension: .png, .svg, .pdf, ...) and closed.
# A function that draws one panel takes ``ax=`` (a matplotlib Axes) to draw into.


class _Pyplot:
    """The three pyplot calls of this module, without importing pyplot (0.4 s) unless
    the caller already has: then the figures are pyplot's (``plt.show()``, notebooks);
    else they are plain ``matplotlib.figure.Figure`` objects, drawn by Agg."""

    @staticmethod
    def subplots(*args, figsize=None, **kwargs):
        plt = sys.modules.get("matplotlib.pyplot")
        if plt is not None:
            return plt.subplots(*args, figsize=figsize, **kwargs)
        from matplotlib.figure import Figure

        fig = Figure(figsize=figsize)
        return fig, fig.subplots(*args, **kwargs)

    @staticmethod
    def close(fig) -> None:
        plt = sys.modules.get("matplotlib.pyplot")
        if plt is not None:
            plt.close(fig)

    @staticmethod
    def get_cmap(name: str):
        import matplotlib

        return matplotlib.colormaps[name]


def _plt() -> _Pyplot:
    return _Pyplot()


def save_figure(fig, path) -> None:
    """Save a figure atomically and close it. The format follows the extension
    (``.png``, ``.svg``, ``.pdf``, ...; PNG when there is none)."""
    plt = _plt()
    ext = os.path.splitext(os.fspath(path))[1].lstrip(".").lower() or "png"
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, format=ext))
    finally:
        plt.close(fig)


def plot_solution(sol, path=None, title: str = "") -> Figure:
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
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_before_after(before, after, path=None, title: str = "") -> Figure:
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
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_convergence(history: dict, path=None, title: str = "") -> Figure:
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
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_audit(aud, path=None, title: str = "") -> Figure:
    """Stacked power terms of an :class:`~difffun.Audit`: where the input power goes."""
    plt = _plt()
    t = np.asarray(aud.t)
    p = {k: np.asarray(v) for k, v in aud.powers.items()}
    sinks = [
        ("kinetic_rate", "dE_k/dt"),
        ("gravitational_rate", "dE_g/dt"),
        ("elastic_rate", "dE_e/dt"),
        ("wire_damping", "wire damping"),
        ("car_damping", "car damping"),
        ("friction", "friction"),
        ("mass_transfer", "mass transfer"),
        ("wire_work", "wire work (tension-only)"),
        ("gear_loss", "gear loss"),
    ]
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True,
                                  gridspec_kw={"height_ratios": [3, 1]})
    pos = np.zeros_like(t)
    neg = np.zeros_like(t)
    for key, label in sinks + [("stiffness_variation", "−P_k (stiffness variation)")]:
        y = -p[key] if key == "stiffness_variation" else p[key]
        if not np.any(np.abs(y) > 0):
            continue
        up = np.maximum(y, 0)
        down = np.minimum(y, 0)
        ax.fill_between(t, pos, pos + up, step=None, alpha=0.7, label=label)
        ax.fill_between(t, neg, neg + down, alpha=0.7, color=ax.collections[-1].get_facecolor())
        pos, neg = pos + up, neg + down
    ax.plot(t, p["motor"], "k", lw=1.2, label="motor power")
    ax.plot(t, p["input"], "k--", lw=0.8, label="capstan power M·Θ̇")
    ax.set_ylabel("power, W")
    ax.legend(fontsize=7, ncol=3, loc="upper right")
    ax.set_title(title or "power audit")
    ax.grid(alpha=0.3)
    ax2.plot(t, p["residual"], "r", lw=0.8)
    ax2.set_ylabel("balance residual, W")
    ax2.set_xlabel("t, s")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_drive(sol, aud, limits, path=None, title: str = "") -> Figure:
    """Motor torque, speed and power over time, and the torque-speed plane, with the
    motor's limits drawn in (when given)."""
    plt = _plt()
    t = np.asarray(sol.t)
    m = np.asarray(aud.motor_torque)
    w = np.asarray(aud.motor_speed)
    pw = np.asarray(aud.powers["motor"])
    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    axes[0, 0].plot(t, m)
    axes[0, 0].set_ylabel("motor torque, N m")
    axes[0, 1].plot(t, w)
    axes[0, 1].set_ylabel("motor speed, rad/s")
    axes[1, 0].plot(t, pw / 1e3)
    axes[1, 0].set_ylabel("motor power, kW")
    axes[1, 1].plot(w, m, lw=1)
    axes[1, 1].set_xlabel("motor speed, rad/s")
    axes[1, 1].set_ylabel("motor torque, N m")
    if limits is not None:
        lim = float(limits.max_torque)
        for s in (-1, 1):
            axes[0, 0].axhline(s * lim, color="r", ls="--", lw=0.8)
        ws = np.linspace(min(w.min(), -abs(w).max()), max(w.max(), abs(w).max()), 200)
        curve = np.asarray(limits.limit(ws))
        axes[1, 1].plot(ws, curve, "r--", lw=0.8, label="motor limit")
        axes[1, 1].plot(ws, -curve, "r--", lw=0.8)
        pmax = float(limits.max_power)
        if np.isfinite(pmax):
            for s in (-1, 1):
                axes[1, 0].axhline(s * pmax / 1e3, color="r", ls="--", lw=0.8)
        axes[1, 1].legend(fontsize=8)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_xlabel("t, s")
    axes[0, 1].set_xlabel("t, s")
    fig.suptitle(title or "drive")
    fig.tight_layout()
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_identification(result, index: int, path=None) -> Figure:
    """Measured vs fitted for experiment ``index`` of an ``IdentificationResult``: one
    panel per channel (its unit and RMS residual in the title). Saved when ``path`` is
    given (atomically, format from the extension)."""
    plt = _plt()
    fitted = result.fits[index]
    name = result.experiments[index]
    chans = [c for c in fitted if c != "t"]
    t = np.asarray(fitted["t"])
    height = 1.9 * len(chans) + 1.0
    fig, axes = plt.subplots(
        len(chans), 1, figsize=(9, height), sharex=True, squeeze=False
    )
    # Fixed margins: tight_layout costs about a second per figure.
    fig.subplots_adjust(
        left=0.13, right=0.98, top=1 - 0.75 / height, bottom=0.5 / height, hspace=0.45
    )
    for ax, c in zip(axes[:, 0], chans, strict=True):
        meas, pred = fitted[c]
        ax.plot(t, meas, ".", ms=1.5, color="0.55", label="measured")
        ax.plot(t, pred, "-", lw=1.2, color="C3", label="fitted")
        rms = result.rms_residuals[name][c]
        ax.set_ylabel(f"{c}\n[{COLUMN_UNITS[c]}]", fontsize=8)
        ax.set_title(f"{c}: RMS residual {rms:.3g} {COLUMN_UNITS[c]}", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="best")
    axes[-1, 0].set_xlabel("t [s]")
    est = ", ".join(f"{k} = {v:.4g}" for k, v in result.estimates.items())
    fig.suptitle(f"{name}: measured vs fitted\n{est}", fontsize=9)
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_sweep_metric(table, metric: str, ax=None, path=None) -> Figure:
    """One metric of a 1-D or 2-D :class:`~difffun.SweepTable` in one panel: a curve
    over the axis, or a heatmap over the two axes (points that are not ok in grey,
    the worst point marked with a red x).

    Args:
        table: the sweep's table (``df.sweep``), on a grid of one or two axes.
        metric: one of ``table.metrics``.
        ax: a matplotlib Axes to draw into; default a new figure.
        path: save the figure there (format from the extension) and close it.

    Returns:
        The Figure the panel is in.
    """
    plt = _plt()
    names = list(table.axes)
    if metric not in table.metrics:
        raise ValueError(f"plot_sweep_metric: {metric!r} is not a metric of this "
                         f"table ({', '.join(table.metrics)})")
    if len(names) not in (1, 2):
        raise ValueError("plot_sweep_metric draws a sweep over one or two axes; this "
                         f"one has {len(names)}: {', '.join(names)}")
    if ax is None:
        _, ax = plt.subplots(figsize=(5.2, 3.8))
    fig = ax.figure
    unit = METRIC_UNITS[metric]
    if len(names) == 1:
        ax.plot(table.axes[names[0]], table[metric], ".-")
        ax.set_title(f"{metric} [{unit}]", fontsize=9)
        ax.set_xlabel(names[0], fontsize=8)
    else:
        x, y = table.axes[names[0]], table.axes[names[1]]
        z = np.asarray(table.as_grid(metric), dtype=float).T  # rows: the second axis
        cmap = plt.get_cmap("viridis").with_extremes(bad="0.8")
        mesh = ax.pcolormesh(x, y, np.ma.masked_invalid(z), cmap=cmap,
                             shading="nearest")
        fig.colorbar(mesh, ax=ax, label=unit)
        worst = table.worst()[metric]
        if worst is not None:
            ax.plot(worst[names[0]], worst[names[1]], "rx", ms=8, mew=2)
        bad = int(np.sum(~np.isfinite(z)))
        ax.set_title(metric + (f" ({bad} not ok: grey)" if bad else ""), fontsize=9)
        ax.set_xlabel(names[0], fontsize=8)
        ax.set_ylabel(names[1], fontsize=8)
    if path is not None:
        save_figure(fig, path)
    return fig


def plot_sweep(table, path=None) -> Figure:
    """Every metric of a 1-D or 2-D sweep, one :func:`plot_sweep_metric` panel each
    (curves, or heatmaps with each metric's worst point marked): the figure
    ``difffun sweep`` writes."""
    plt = _plt()
    n = len(table.metrics)
    two = len(table.axes) == 2
    cols = min(n, 3) if two else 3
    rows = -(-n // cols)
    size = (5.2 * cols, 3.8 * rows) if two else (4 * cols, 2.6 * rows)
    fig, axes = plt.subplots(rows, cols, figsize=size, squeeze=False)
    for a, m in zip(axes.flat, table.metrics, strict=False):
        plot_sweep_metric(table, m, ax=a)
    for a in list(axes.flat)[n:]:
        a.axis("off")
    if two:
        fig.suptitle("worst point of each metric: red x", fontsize=9)
        fig.tight_layout(rect=(0, 0, 1, 0.985))
    else:
        fig.tight_layout()
    if path is not None:
        save_figure(fig, path)
    return fig
