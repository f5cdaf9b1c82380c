"""Figures of crane runs, like the slides' (matplotlib, imported lazily, Agg)."""

from __future__ import annotations

import numpy as np

from ..plotting import _plt, save_figure

__all__ = ["plot_run", "plot_comparison"]


def plot_run(sol, path, title: str = "") -> None:
    """One PNG with the slides' six panels: θ, x, l, F_x, τ against t, and θ̇ against θ.

    Args:
        sol: a single-run :class:`~difffun.crane.CraneSolution`.
        path: the PNG to write (atomically).
        title: the figure title.
    """

    plt = _plt()
    t = np.asarray(sol.t)
    target = np.asarray(sol.scenario.target)
    fig, ax = plt.subplots(2, 3, figsize=(13, 7))
    panels = [
        (ax[0, 0], np.degrees(np.asarray(sol.theta)), 0.0, "θ(t) [deg]"),
        (ax[0, 1], np.asarray(sol.x), target[0], "x(t) [m]"),
        (ax[0, 2], np.asarray(sol.l), target[1], "l(t) [m]"),
        (ax[1, 0], np.asarray(sol.F_x), None, "F_x [N]"),
        (ax[1, 1], np.asarray(sol.tau), None, "τ [N m]"),
    ]
    for a, y, ref, label in panels:
        a.plot(t, y)
        if ref is not None:
            a.axhline(ref, color="k", lw=0.6, ls="--")
        a.set_xlabel("time [s]")
        a.set_ylabel(label)
        a.grid(alpha=0.3)
    a = ax[1, 2]
    a.plot(np.asarray(sol.theta), np.asarray(sol.theta_dot))
    a.plot([0.0], [0.0], "k+")
    a.set_xlabel("θ [rad]")
    a.set_ylabel("θ̇ [rad/s]")
    a.set_title("phase plot")
    a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)


def plot_comparison(named_solutions: dict, path, title: str = "") -> None:
    """θ, x and l of several runs on shared axes (e.g. default against tuned gains).

    Args:
        named_solutions: label → single-run :class:`~difffun.crane.CraneSolution`.
        path: the PNG to write (atomically).
    """

    plt = _plt()
    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    for label, sol in named_solutions.items():
        t = np.asarray(sol.t)
        ax[0].plot(t, np.degrees(np.asarray(sol.theta)), label=label)
        ax[1].plot(t, np.asarray(sol.x), label=label)
        ax[2].plot(t, np.asarray(sol.l), label=label)
    for a, label in zip(ax, ["θ [deg]", "x [m]", "l [m]"], strict=True):
        a.set_xlabel("time [s]")
        a.set_ylabel(label)
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)
