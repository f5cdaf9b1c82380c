"""Long logs cut into windows: each window one experiment of the joint fit, with its
own input correction and fitted start state (see identify's ``window``)."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from .._engine.drives import CapstanKinematics, MotorTorque
from .logs import SmoothedTorque, SmoothingSplineLaw
from .residuals import _Data, _residuals_and_jacobian

#: Scale of the fitted start state of a window (m, m/s; rad, rad/s in torque mode).
_START_SCALE = 1e-3


def _window_bounds(n: int, n_win: int):
    """(first, last, first counted) sample of each window: windows of equal sample
    count N + 1 that share their end samples (each is counted once, by the earlier
    window); the last one ends at the last sample and counts what is left."""
    size = -(-(n - 1) // n_win)  # N, rounded up
    out = []
    for j in range(n_win):
        a = min(j * size, n - 1 - size)
        b = a + size
        first = 0 if j == 0 else out[-1][1] + 1
        out.append((a, b, first))
        if b >= n - 1:
            break
    return out


def _add_windows(
    at_zero,
    data,
    structs,
    meta,
    log,
    holder,
    mode,
    n_win,
    spacing,
    struct,
    common,
    check,
    smoothing_meta,
    known,
):
    """The experiments of a long log cut into windows (see identify's ``window``).

    Each window is the log's smoothed input on its samples (the same piecewise
    polynomial, times shifted to start at 0), with its own input correction, and
    starts from a *fitted* state (reference: the state that the previous window
    reaches at the starting guess), except the first, which starts from the log's
    steady motion as a whole-log fit does. Each sample counts once; the windows of
    a log share its noise levels."""
    t = log.t
    bounds = _window_bounds(t.shape[0], n_win)
    coefs = np.asarray(holder.coefs)
    n_state = 4 if mode == "capstan" else 6
    n_fit = known["n_fit"]
    measured_all = np.stack([log[c] for c in known["channels"]])
    shared = None  # (times, basis on device): the same for evenly spaced windows
    v0 = jnp.asarray(known["v0"], dtype=float)
    prev = None  # (first sample, saved states) of the previous window at the guess
    for j, (a, b, first) in enumerate(bounds):
        tw = t[a : b + 1] - t[a]
        if mode == "capstan":
            law = SmoothingSplineLaw(tw, coefs[a:b], known["radius"], spacing)
            drive, holder_w = CapstanKinematics(law), law
        else:
            holder_w = SmoothedTorque(tw, coefs[a:b], spacing)
            drive = MotorTorque(holder_w)
        base, basis = holder_w.samples(tw)
        if (
            shared is not None
            and shared[0].shape == tw.shape
            and np.allclose(shared[0], tw, rtol=0.0, atol=1e-9 * (tw[-1] / tw.size))
            and shared[1].shape == basis.shape
        ):
            basis_dev = shared[1]
        else:
            basis_dev = jnp.asarray(basis)
            shared = (tw, basis_dev)
        weight = np.ones(tw.shape)
        weight[: first - a] = 0.0
        free = j > 0
        y0_ref = np.zeros(n_state)
        if free:
            y0_ref = prev[1][a - prev[0]]
        d = _Data(
            params=known["params"],
            drive=drive,
            v0=v0,
            corr_scale=jnp.asarray(known["corr_unit"], dtype=float),
            ts=jnp.asarray(tw),
            input_base=jnp.asarray(base),
            input_corr=basis_dev,
            measured=jnp.asarray(measured_all[:, a : b + 1]),
            ref=jnp.asarray(known["ref"], dtype=float),
            scale=jnp.asarray(known["scale"], dtype=float),
            weight=jnp.asarray(weight),
            y0_ref=jnp.asarray(y0_ref, dtype=float),
            y0_scale=jnp.full(n_state, _START_SCALE),
            v0_statics=v0,
        )
        st = dataclasses.replace(struct, free_start=free, masked=True)
        k_corr = holder_w.n_correction
        n_nuis = k_corr + (n_state if free else 0)
        outputs = _residuals_and_jacobian(jnp.zeros(n_fit + n_nuis), d, st)
        at_zero[len(data)] = outputs
        ok = outputs[3]
        prev = (a, np.asarray(outputs[5]))
        data.append(d)
        structs.append(st)
        cnt = b - first + 1
        meta.append(
            {
                **common,
                "dof": np.array(
                    [cnt - (1 if o else 0) for o in common["offsets"]], dtype=float
                ),
                "n": cnt,
                "n_corr": n_nuis,
                "n_input_corr": k_corr,
                "window": (a, b, first),
                "check": check if j == 0 else None,
                "smoothing": {
                    **smoothing_meta,
                    "windows": len(bounds),
                    "correction_terms": k_corr * len(bounds),
                },
            }
        )
        if not bool(ok):
            break  # the evaluation at the guess fails and explains why
