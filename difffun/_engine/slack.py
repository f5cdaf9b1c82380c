"""Slack-wire intervals of a tension-only run, located with ``diffrax.Event`` (issue 7).

A tension-only wire (``FunicularParams.tension_only``) carries Φ(T), the smooth positive
part of model.md's linear tension T = k·e + σw·ė. The wire is *slack* while T < 0: the
linear law would push, the real wire hangs loose and its force is (nearly) zero.

The run is integrated a second time in segments. Each segment ends at the next sign
change of either wire's T, found by a ``diffrax.Event`` with a Newton root finder on the
solver's dense interpolant, so every onset and end of slack is located to the solver's
tolerance rather than to the sampling interval, or at the law's next breakpoint: where
the law's acceleration steps, the planner's capstan speed (hence T) jumps, and a jump
across zero is an event exactly at the breakpoint, not a root inside a step. The next segment restarts there with the
sign of that wire's condition flipped. Events are downcrossings of ±T only, so a
restart exactly on the root does not trigger again.

The segments run in a ``lax.while_loop``: the detection is forward-only (it is not
differentiated; the sampled solution is, as usual).
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array

from .._plant import model
from .solve import integrate

__all__ = ["SlackIntervals", "slack_intervals"]


class SlackIntervals(eqx.Module):
    """Where each wire was slack (linear tension < 0).

    Attributes:
        start, end: shape (2, max_intervals): onset and end times (s) of the slack
            intervals of wire 1 (row 0) and wire 2 (row 1), NaN-padded. An interval
            still open at the end of the run ends at the run's duration.
        count: number of intervals of each wire, shape (2,).
        complete: False if the event budget ran out before the end of the run (then
            later intervals are missing).
    """

    start: Array
    end: Array
    count: Array
    complete: Array

    def total_time(self):
        """Total slack time of each wire, s."""
        return jnp.nansum(self.end - self.start, axis=-1)

    def to_dict(self) -> dict:
        """Plain lists (for JSON): ``{"wire1": [[start, end], ...], "wire2": ...}``."""

        out = {}
        for i in range(2):
            n = int(self.count[i])
            out[f"wire{i + 1}"] = [
                [float(a), float(b)]
                for a, b in zip(np.asarray(self.start[i, :n]), np.asarray(self.end[i, :n]))
            ]
        out["complete"] = bool(self.complete)
        return out


def slack_intervals(drive, p, st, v0, duration, options, breaks,
                    max_intervals: int = 32):
    """Locate the slack intervals of both wires over [0, duration] (see module doc).

    ``breaks``: the run's breakpoints (s), in ascending order inside [0, duration]."""
    stop = jax.lax.stop_gradient
    # Forward-only: cut every derivative into the loop (a while_loop has no reverse
    # mode), including the ones closed over through the drive, params and statics.
    arrays, static = eqx.partition((drive, p, st, v0, breaks), eqx.is_inexact_array)
    drive, p, st, v0, breaks = eqx.combine(
        jax.tree_util.tree_map(stop, arrays), static)
    y0 = drive.initial_state(p, st, v0)

    def field(t, y, args):
        return drive.vector_field(t, y, p, st, v0)

    def linear(t, y):
        m = drive.motion(t, y, p, st, v0)
        return jnp.stack(
            model.linear_tensions(p, st, m.s, m.vs, m.x1, m.v1, m.x2, m.v2)
        )

    def left(t, t_end):
        """``t``, or just before the segment's end: the law may jump at a breakpoint,
        and the condition must be the left limit there, so that a jump of the linear
        tension across zero is not mistaken for a root inside the last step."""
        return jnp.where(t >= t_end, t_end - 1e-12 * (1.0 + jnp.abs(t_end)), t)

    def cond(i):
        def fn(t, y, args, **kwargs):
            signs, t_end = args
            return signs[i] * linear(left(t, t_end), y)[i]

        return fn

    event = diffrax.Event(
        [cond(0), cond(1)],
        root_finder=optx.Newton(rtol=1e-8, atol=1e-8),
        direction=False,
    )
    n_events = 2 * max_intervals + 2 + breaks.shape[0]

    def segment_end(t):
        """The next breakpoint after ``t``, or the end of the run: segments never
        contain a breakpoint, where the tension may jump."""
        later = jnp.where(breaks > t + 1e-12 * (1.0 + jnp.abs(t)), breaks, duration)
        return jnp.minimum(jnp.min(later, initial=duration), duration)

    def segment(t0, y, signs, t_end):
        sol = integrate(
            field, y, t0, t_end, None, (signs, t_end), options=options, event=event,
        )
        return sol.ts[-1], sol.ys[-1], sol.event_mask, sol.result

    # Signs: +1 while taut (watch for T going below 0), −1 while slack.
    signs0 = jnp.where(linear(0.0, y0) > 0, 1.0, -1.0)
    times = jnp.full((2, max_intervals, 2), jnp.nan)
    times = times.at[:, 0, 0].set(jnp.where(signs0 < 0, 0.0, jnp.nan))
    count0 = jnp.where(signs0 < 0, 1, 0).astype(jnp.int32)

    def body(carry):
        t, y, signs, times, count, k, _ = carry
        t_end = segment_end(t)
        t1, y1, mask, result = segment(t, y, signs, t_end)
        crossed = jnp.stack([mask[0], mask[1]]) & (t1 < duration)
        # No root inside: at a breakpoint, a wire whose tension jumps across zero
        # changes state exactly there (the right limit has the other sign).
        at_break = ~jnp.any(crossed) & (t1 >= t_end) & (t_end < duration)
        jumped = at_break & (signs * linear(t1, y1) < 0)
        fired = crossed | jumped
        # A wire going slack opens an interval; one becoming taut closes it.
        opens = fired & (signs > 0)
        closes = fired & (signs < 0)
        idx_open = jnp.clip(count, 0, max_intervals - 1)
        idx_close = jnp.clip(count - 1, 0, max_intervals - 1)
        rows = jnp.arange(2)
        room = count < max_intervals
        times = times.at[rows, idx_open, 0].set(
            jnp.where(opens & room, t1, times[rows, idx_open, 0])
        )
        times = times.at[rows, idx_close, 1].set(
            jnp.where(closes, t1, times[rows, idx_close, 1])
        )
        count = count + (opens & room).astype(jnp.int32)
        signs = jnp.where(fired, -signs, signs)
        done = t1 >= duration
        return t1, y1, signs, times, count, k + 1, done

    def keep_going(carry):
        *_, k, done = carry
        return (~done) & (k < n_events)

    carry = (
        jnp.zeros(()), y0, signs0, times, count0, jnp.zeros((), jnp.int32),
        jnp.zeros((), bool),
    )
    t, y, signs, times, count, k, done = jax.lax.while_loop(
        keep_going, body, jax.tree_util.tree_map(stop, carry)
    )
    # Close intervals still open at the end of the run.
    rows = jnp.arange(2)
    last = jnp.clip(count - 1, 0, max_intervals - 1)
    still_open = (signs < 0) & (count > 0)
    times = times.at[rows, last, 1].set(
        jnp.where(still_open, duration, times[rows, last, 1])
    )
    return SlackIntervals(
        start=times[..., 0], end=times[..., 1], count=count, complete=t >= duration
    )
