"""Peaks along the solver's steps: the fast engine's comfort metrics without samples.

Every metric but the stop distances is a maximum over the run of one operand (|s|,
−s or s of a signal s: accelerations, jerks, tensions, torque, positions after the
law's end; ``difffun._objectives.operand_spec``). Sampling the run every 10 ms and
observing 2,400 samples after the solve cost 10x the integration; here the loop
carries, per member:

* the signals and their exact rates along the flow at the current step end: the
  values from the drive's motion that the step's last (FSAL) stage evaluates with its
  vector field (``AbstractDrive.field_and_motion``), the rates from one JVP of
  ``drive.motion`` (the jerks are the accelerations' rates, as in the observer);
* per operand, the running maximum over the step ends (exact; left and right limits
  at a breakpoint) and over each step's interior estimate: the extremum of the cubic
  Hermite interpolant of the signal from the values and rates at the step's ends
  (:func:`step_estimates`);
* for the operands that read a rate (the jerks), whose interior estimate is the
  derivative of that cubic and so one order less accurate, the step where the
  estimate was highest, which :meth:`StepPeaks.refine` takes again after the loop
  (its start state was kept) and evaluates exactly there: the dense interpolant's
  state, observed as ``simulate`` observes a sample, at the estimated point, δ = 0.1
  of the step either side and the vertex of the parabola through those three. A
  refined peak is never above the supremum along the dense output.

An estimated peak (every signal's own values: accelerations, tensions, torque,
positions) may lie on either side of the supremum along the dense output, by the
cubic's error (of order h⁴ times the signal's fourth derivative): in a trial run of
``tests/test_batch_sweep.py``'s point at rtol = atol = 1e-9, a maximum tension 3e-7
(relative) below the 1 ms samples, where 10 ms sampling is off by 1e-5. Until
2026-12-25 every operand was refined, and the signals at a step end were evaluated
apart from its last stage.
Measured in one run of two rounds (``experiments/bench_batch.py --metrics-only``;
bench_batch_metrics_jerks_only.json and bench_batch_metrics_every_peak_refined.json):
all 13 metrics at 0.45x the stop-distance-only rate against 0.27x (first round 0.46x
against 0.24x); at rtol 1e-10 the same accuracy figures but the car accelerations'
(3.1e-6 to 3.0e-6); at the workload tolerance 1e-6, 89 steps a run, errors up to 8.9x
larger (the planner's wire-2 minimum tension 3.8e-4 against 4.3e-5 refined; 10 ms
sampling 2.3e-3).

Since then each signal's rate is computed once (:meth:`StepPeaks.signals`, the
division of ``plan._ONE``): XLA:CPU had copied the JVP's chain of cheap operations
into every estimate that read a rate (HLO of the loop: the tangent operations 2,039
in 47 kernels, against 1,041 in 35 after; trial dumps, 2026-12-25). All 13 metrics at
0.53x and 0.55x against 0.47x and 0.43x before (bench_batch_metrics.json and
bench_batch_metrics_before.json, two rounds); the same accuracy figures.

The earlier design, every operand refined, and its measurements: at rtol 1e-10 at
least 4.6x closer to 1 ms sampling than 10 ms sampling; all 13 metrics at 0.24x the
stop-distance-only throughput (10 ms sampling: 0.05x; bench_batch.json of 2026-12-24
at 8e518be; 0.22x at dcb6959, with the signals stacked,
bench_batch_stacked_signals.json; 0.29x and 0.06x before difffun's own sine and cosine
in the cycloidal law, which sped the integration up 2x and the metrics less). Its
floor: the signals and their rates at every step end alone, without the estimates,
the kept steps and the refinement, 0.48x (profile_batch_peaks_2026-12-24.json).
Where it went (one device, 1024 points, each addition measured in its own process,
2026-12-16): the carried state alone 0.84x, with ``drive.motion`` at every step end
0.56x, with its JVP 0.45x, with the estimates and kept steps 0.41x, with the
refinement 0.25-0.30x.

Tried on 2026-12-24 on the earlier design and not kept (trial runs and XLA:CPU's
per-kernel profile; none was measurably faster than that design in alternated runs,
some were slower): the estimates
vectorised over the operand rows, with a step's estimates waiting one iteration in the
loop state before the kept steps read them (XLA otherwise evaluated them again inside
each kept entry's selection), the point of the estimate found again in :meth:`refine`,
the state packed into a few vectors, the signals' stack held as scalars (stacked along
the vmapped axis, XLA computed every signal's formula for each entry); and
``jax.lax.optimization_barrier`` around the signals, which XLA:CPU removes before
fusion.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .. import _objectives as objectives
from .._objectives import operand_function

__all__ = ["StepPeaks", "motion_fields", "signal_fields", "k_stack", "step_estimates"]

#: Where around the estimated point the refinement evaluates the signal exactly, as a
#: fraction of the step (then at the parabola's vertex, within twice this).
REFINE_DELTA = 0.1


def motion_fields(m) -> dict:
    """The signals the metrics read that a :class:`~difffun.Motion` holds (one point
    or many): all but the jerks."""
    return {
        "car1_position": m.x1,
        "car2_position": m.x2,
        "car1_acceleration": m.a1,
        "car2_acceleration": m.a2,
        "wire1_tension": m.tension1,
        "wire2_tension": m.tension2,
        "motor_torque": m.torque,
    }


def signal_fields(m, jerk) -> dict:
    """Every signal the metrics read, from the observer's motion and jerks."""
    return {**motion_fields(m), "car1_jerk": jerk[..., 0], "car2_jerk": jerk[..., 1]}


def _rate_of(signal: str) -> str | None:
    """The signal whose rate ``signal`` is (a car's jerk: its acceleration's)."""
    if signal.endswith("_jerk"):
        return signal.replace("_jerk", "_acceleration")
    return None


def k_stack(h, ks):
    """The stages as the dense interpolant takes them: per state component, the
    (stages,) array of h·k."""
    return tuple(jnp.stack([h * k[i] for k in ks]) for i in range(len(ks[0])))



def _pick(thetas, values):
    """(max, θ at the max, min, θ at the min) over candidate points (per signal),
    by selects rather than an arg-max and a gather (cheaper inside the loop)."""
    hi, th_hi, lo, th_lo = values[0], thetas[0], values[0], thetas[0]
    for th, v in zip(thetas[1:], values[1:], strict=True):
        up, down = v > hi, v < lo
        hi, th_hi = jnp.where(up, v, hi), jnp.where(up, th, th_hi)
        lo, th_lo = jnp.where(down, v, lo), jnp.where(down, th, th_lo)
    return hi, th_hi, lo, th_lo


def step_estimates(s0, d0, s1, d1, h, lo):
    """Where each signal and its rate peak inside a step, estimated from the cubic
    Hermite interpolant of the signal on θ ∈ [lo, 1] (values ``s0``, ``s1`` and rates
    ``d0``, ``d1`` per second at the step's ends, step size ``h``).

    Returns two ``(max, θ_max, min, θ_min)``: of the cubic p (its ends and the roots
    of p'(θ) = Aθ² + Bθ + C, from the cancellation-free q = −(B + sign(B)·√(B² −
    4AC))/2, θ = q/A and C/q, which also covers A = 0) and of its rate p'(θ)/h (its
    ends, which are the exact rates, and the vertex −B/2A). Roots outside [lo, 1] or
    complex ones are clipped into it, which adds nothing above the cubic's extrema.
    The values' extrema are the estimated peaks of :class:`StepPeaks`; the rate's
    only choose the step and the point that :meth:`StepPeaks.refine` evaluates
    exactly.
    """
    m0, m1 = h * d0, h * d1
    a = 6.0 * (s0 - s1) + 3.0 * (m0 + m1)
    b = 6.0 * (s1 - s0) - 4.0 * m0 - 2.0 * m1
    c = m0
    q = -0.5 * (b + jnp.where(b >= 0, 1.0, -1.0) * jnp.sqrt(
        jnp.maximum(b * b - 4.0 * a * c, 0.0)))
    safe = functools.partial(jnp.where, a != 0)
    # One reciprocal of A and of h each (divisions are the costly part of these
    # estimates inside the loop).
    inv_a = 1.0 / safe(a, 1.0)
    inv_h = 1.0 / h
    roots = [
        jnp.clip(r, lo, 1.0)
        for r in (safe(q * inv_a, lo),
                  jnp.where(q != 0, c / jnp.where(q != 0, q, 1.0), lo))
    ]
    vertex = jnp.clip(safe(-0.5 * b * inv_a, lo), lo, 1.0)
    lo = jnp.broadcast_to(lo, s0.shape)
    ones = jnp.ones_like(s0)

    def cubic(th):  # p(θ) = s0 + Cθ + (B/2)θ² + (A/3)θ³
        return s0 + th * (c + th * (0.5 * b + th * (a * (1.0 / 3.0))))

    def rate(th):
        return (c + th * (b + th * a)) * inv_h

    values = _pick([lo, ones, *roots], [cubic(lo), s1, *(cubic(r) for r in roots)])
    rates = _pick([lo, ones, vertex], [rate(lo), d1, rate(vertex)])
    return values, rates


def _window_start(end, t0, h):
    """Where in the step [t0, t0 + h] the law's end falls, as θ in [0, 1] (the
    operands measured after it look at θ ≥ this)."""
    return jnp.clip((end - t0) / jnp.where(h > 0, h, 1.0), 0.0, 1.0)


def _end_time(lane):
    """When the lane's manoeuvre ends, s."""
    return jnp.asarray(lane.drive.end_time(lane.v0), dtype=float)


def _vertex(th, v, delta):
    """Per row: the vertex θ of the parabola through the points (th[:, k], v[:, k]),
    k = 0, 1, 2 (the middle point where they are degenerate), within 2δ of the
    middle point."""
    (x0, x1, x2), (f0, f1, f2) = th.T, v.T
    den = (x0 - x1) * (x0 - x2) * (x1 - x2)
    num_a = x2 * (f1 - f0) + x1 * (f0 - f2) + x0 * (f2 - f1)
    num_b = x2 * x2 * (f0 - f1) + x1 * x1 * (f2 - f0) + x0 * x0 * (f1 - f2)
    ok = (den != 0) & (num_a != 0)
    vertex = jnp.where(ok, -num_b / (2.0 * jnp.where(ok, num_a, 1.0)), x1)
    return jnp.clip(vertex, x1 - 2 * delta, x1 + 2 * delta)


class StepPeaks:
    """The peaks along the steps of one fast-engine chunk (used while tracing):
    the loop state's entries ``signals``, ``peaks`` and ``best`` (:meth:`initial`,
    :meth:`advance`, :meth:`fresh`) and the metrics' maxima (:meth:`refine`)."""

    def __init__(self, names, loop):
        self.loop = loop
        self.spec = objectives.operand_spec(names)
        # The motion signals whose values and rates the steps carry (a jerk is its
        # car's acceleration's rate).
        self.signal_names = tuple(
            dict.fromkeys(_rate_of(v[0]) or v[0] for v in self.spec.values()))
        ops = list(self._operands())
        kinds = {"abs": 0, "neg": 1, "id": 2}
        # Per operand: signal index, reads the rate, kind code, after the law's end.
        self._index = tuple(np.asarray(c) for c in (
            [o[0] for o in ops], [int(o[1]) for o in ops], [kinds[o[2]] for o in ops],
            [o[3] for o in ops]))
        # The operands refined after the loop: those reading a rate (the jerks), whose
        # interior estimate is the derivative of a cubic, one order less accurate.
        # The others take their estimate itself (module docstring).
        self.refined = np.flatnonzero(self._index[1]).tolist()

    def initial(self, lane, y0, f0) -> dict:
        """The peaks' state at t = 0."""
        n, k = len(self.spec), len(self.refined)
        zeros = jnp.zeros((k,))
        return {
            "signals": self.signals(lane, jnp.asarray(0.0), y0, f0),
            "peaks": tuple(jnp.asarray(-jnp.inf) for _ in range(n)),
            "best": {
                "estimate": jnp.full((k,), -jnp.inf), "theta": zeros, "t0": zeros,
                "t1": jnp.ones((k,)), "y0": tuple(zeros for _ in y0),
            },
        }

    def fresh(self, lane, fresh, t, y, f, S):
        """The signals at a step's start after a breakpoint (the right limit; ``f``
        the FSAL derivative evaluated there), elsewhere the carried ones."""
        return jax.tree_util.tree_map(functools.partial(jnp.where, fresh),
                                      self.signals(lane, t, y, f), S["signals"])

    def signals(self, lane, t, y, f, motion=None):
        """The motion signals the peaks read at (t, y) and their exact rates along the
        flow ``f`` (/s): one JVP of ``drive.motion`` in the direction (1, f), which
        gives the jerks as the accelerations' rates, as the observer does. Two tuples
        (values, rates), one entry per signal, only those an operand reads. The
        values are taken from ``motion`` where given (the drive's motion at (t, y),
        evaluated with the last stage's field), else from the JVP's primal.

        Stacked into arrays, the loop's costliest kernels were concatenations of
        these signals' formulas, and all 13 metrics ran at 0.211x the stop-only rate
        against 0.249x unstacked (means of four alternated trial runs each of
        ``experiments/profile_batch_peaks.py --child all13``, 2026-12-24), although
        unstacked the loop runs more kernels (about 500 an iteration instead of
        400)."""

        def values(tt, yy):
            fields = motion_fields(lane.drive.motion(
                tt, jnp.stack(yy), lane.p, lane.st, lane.v0))
            return tuple(fields[n] for n in self.signal_names)

        primal, rates = jax.jvp(values, (t, tuple(y)), (jnp.ones_like(t), tuple(f)))
        if motion is not None:
            fields = motion_fields(motion)
            primal = tuple(fields[n] for n in self.signal_names)
        # Each rate in one kernel (plan._ONE), not again in every estimate reading it.
        return primal, tuple(lane.materialise(r) for r in rates)

    def _operands(self):
        """Per operand: (index of its motion signal, whether it reads the rate, kind,
        after the law's end)."""
        for signal, kind, after_end in self.spec.values():
            base = _rate_of(signal)
            j = self.signal_names.index(base or signal)
            yield j, base is not None, kind, after_end

    def step_peaks(self, lane, S, sig0, sig1, t0, t1, step, accept):
        """The peaks' state after the step [t0, t1] (``step``: its initial state):
        each operand's running maximum (of the estimates of :func:`step_estimates`,
        whose candidates include the step's ends; for a refined operand, of the
        exact values at the step ends), and, per refined operand, the step and point
        where the estimate was highest so far, for :meth:`refine` (which takes that
        step again: a few state components per operand are carried, not the step's
        stages)."""
        (s0, d0), (s1, d1) = sig0, sig1
        h = t1 - t0
        end = _end_time(lane)
        theta_end = _window_start(end, t0, h)
        est = {}  # per (signal, after the law's end): only the estimates read

        def estimates(ji, ai):
            if (ji, ai) not in est:
                est[ji, ai] = step_estimates(s0[ji], d0[ji], s1[ji], d1[ji], h,
                                             theta_end if ai else 0.0)
            return est[ji, ai]
        # Per operand, its signal's entries by static indices (slices, not a gather:
        # under vmap a gather by index arrays was the loop's costliest kernel,
        # profile_batch_peaks.json of 2026-12-17; in trial runs of 2026-12-24, not
        # artefacts, all 13 metrics went from 0.26x to 0.33x the stop-only rate), its
        # kind's formula chosen here.
        j, rate, kind, after = self._index
        kind_names = [v[1] for v in self.spec.values()]
        guesses, thetas, ends = [], [], []
        for i in range(j.size):
            ji, ri, ki, ai = int(j[i]), int(rate[i]), int(kind[i]), bool(after[i])
            hi, th_hi, lo, th_lo = estimates(ji, ai)[ri]
            if ki == 0:  # |s|
                guess = jnp.maximum(hi, -lo)
                theta = jnp.where(hi >= -lo, th_hi, th_lo)
            elif ki == 1:  # −s
                guess, theta = -lo, th_lo
            else:  # s
                guess, theta = hi, th_hi
            if ai:  # after the law's end only
                guess = jnp.where(t1 < end, -jnp.inf, guess)
            if i not in self.refined:
                # The estimate itself: its candidates include the step's ends (at
                # θ = lo, the law's end where it falls inside the step, and θ = 1).
                ends.append(guess)
                continue
            # A refined operand: its exact values at the step's ends.
            op = operand_function(kind_names[i])
            v0, v1 = (op((d if ri else s)[ji]) for d, s in ((d0, s0), (d1, s1)))
            v_end = jnp.maximum(v0, v1)
            if ai:
                v_end = jnp.where(t0 < end, jnp.where(t1 >= end, v1, -jnp.inf), v_end)
            guesses.append(guess)
            thetas.append(theta)
            ends.append(v_end)
        # One scalar per operand: stacked, XLA fused every operand's estimate into
        # one kernel branching per element (all four tensions ran at 0.50x the
        # stop-only rate, 0.65x unstacked; trial runs, 2026-12-25).
        peaks = tuple(jnp.where(accept, jnp.maximum(p, v), p)
                      for p, v in zip(S["peaks"], ends, strict=True))
        if not self.refined:
            return peaks, S["best"]
        guess, theta = jnp.stack(guesses), jnp.stack(thetas)
        best = S["best"]
        better = accept & (guess > best["estimate"])
        data = {"estimate": guess, "theta": theta, "t0": t0, "t1": t1,
                **step}

        def choose(new, old):
            return jnp.where(better.reshape(better.shape + (1,) * (old.ndim - 1)),
                             new, old)

        return (peaks,
                jax.tree_util.tree_map(
                    lambda new, old: choose(jnp.broadcast_to(new, old.shape), old),
                    data, best))

    def advance(self, lane, S, sig0, t, t1, end, y, y1, ks, accept):
        """The state entries of the peaks after a step to t1 (``accept``: whether
        the step was accepted; ``end``: the last stage's time, state and motion)."""
        # The signals at the FSAL stage's own point (the new state y1; at a breakpoint
        # its time clip, the left limit; the next step starts from the right limit,
        # fresh_f), their values from the motion that stage computed with its field.
        t_end, y_end, motion = end
        # Kept where the step was accepted, else the start's: one value both for the
        # next step and for this step's estimates, which a rejected step discards.
        sig1 = jax.tree_util.tree_map(
            functools.partial(jnp.where, accept),
            self.signals(lane, t_end, y_end, ks[-1], motion), sig0)
        peaks, best = self.step_peaks(
            lane, S, sig0, sig1, t, t1, {"y0": tuple(y)}, accept)
        return {
            "signals": sig1,
            "peaks": peaks,
            "best": best,
        }

    def step_again(self, lane, t0, t1, y0):
        """The dense interpolant of the accepted step [t0, t1] from state ``y0``: the
        step of ``_FastLoop.adaptive_step`` / ``fixed_step`` taken again (the FSAL
        derivative at (t0, y0) is the right limit there, as after a breakpoint)."""
        seg = self.loop.segment_end(self.loop.ends_of(lane), t0)
        h = t1 - t0
        ks, y1, _ = self.loop.stages(lane, t0, y0, lane.field(t0, y0), h,
                                  jnp.nextafter(seg, -jnp.inf))
        return self.loop.solver.interpolation_cls(t0=t0, t1=t1, y0=y0, y1=y1,
                                                  k=k_stack(h, ks))

    def refine(self, lane, S):
        """The operands' maxima. Those not refined (every signal's own values): the
        running maxima over the step ends and the steps' interior estimates. The
        refined ones (the jerks): the exact running maxima at the step ends, and the
        exact signals inside the step where each operand's estimate was highest, at
        the estimate's point and δ = 0.1 of the step either side, then at the vertex
        of the parabola through those three (the dense interpolant's state, observed
        as ``simulate`` observes a sample), so that a refined peak is never above the
        supremum along the dense output."""
        peaks = jnp.stack(S["peaks"])
        if not self.refined:
            return dict(zip(self.spec, peaks, strict=True))
        best, rows = S["best"], self.refined
        after = self._index[3][rows]
        h = best["t1"] - best["t0"]
        lo = jnp.where(after, _window_start(_end_time(lane), best["t0"], h), 0.0)
        # Each operand's chosen step taken again, batched over the operands (one
        # traced copy of the step, not one per operand).
        interp = jax.vmap(self.step_again, in_axes=(None, 0, 0, 0))(
            lane, best["t0"], best["t1"], best["y0"])
        spec = list(self.spec.values())
        names = [spec[i][0] for i in rows]
        kinds = [spec[i][1] for i in rows]

        def observe(tt, *yy):
            return signal_fields(*lane.drive.observe(
                tt, jnp.stack(yy), lane.p, lane.st, lane.v0))

        def exact(thetas):  # (k, m) points -> (k, m) operand values
            th = jnp.clip(thetas, lo[:, None], 1.0)
            t = jnp.minimum(best["t0"][:, None] + th * h[:, None],
                            jnp.nextafter(best["t1"][:, None], -jnp.inf))
            y = jax.vmap(lambda f, tr: jax.vmap(f.evaluate)(tr))(interp, t)
            fields = jax.vmap(jax.vmap(observe))(t, *y)
            return th, jnp.stack([operand_function(kinds[k])(fields[names[k]][k])
                                  for k in range(len(rows))])

        delta = REFINE_DELTA
        # The estimate and δ either side, then the vertex of the parabola through them.
        th, v = exact(best["theta"][:, None] + delta * jnp.asarray([-1.0, 0.0, 1.0]))
        _, fv = exact(_vertex(th, v, delta)[:, None])
        inside = jnp.max(jnp.concatenate([v, fv], axis=1), axis=1)
        inside = jnp.where(best["estimate"] > -jnp.inf, inside, -jnp.inf)
        peaks = peaks.at[jnp.asarray(rows)].max(inside)
        return dict(zip(self.spec, peaks, strict=True))
