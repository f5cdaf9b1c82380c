"""The fast engine: an explicit Runge–Kutta loop over a chunk of points (the solver's
tableau and diffrax's step-size controller; the drive's own vector field and
motion). See the module docstring of ``batch.py`` for why it is faster than
``vmap(simulate)``."""

from __future__ import annotations

import functools
import operator

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

from .. import _objectives as objectives
from .._engine.solve import step_controller
from .._errors import RESULTS
from .peaks import StepPeaks, k_stack
from .plan import (
    _final_signals,
    _Lane,
    _lane,
    _observe,
    _Plan,
    _sample_maxima,
    _shared_time,
    _slots,
    _status_code,
)


def _tableau(solver):
    tab = solver.tableau
    a = [np.asarray(row, dtype=float) for row in tab.a_lower]
    b = np.asarray(tab.b_sol, dtype=float)
    e = None if tab.b_error is None else np.asarray(tab.b_error, dtype=float)
    c = np.asarray(tab.c, dtype=float)
    return a, b, e, c


def _lincomb(coefs, vecs):
    """Σ c_j v_j over tuples of scalars (zero coefficients skipped; summed in order)."""
    terms = [tuple(float(c) * x for x in v)
             for c, v in zip(coefs, vecs, strict=False) if c != 0.0]
    if not terms:
        return tuple(jnp.zeros_like(x) for x in vecs[0])
    return tuple(functools.reduce(operator.add, xs) for xs in zip(*terms, strict=True))


def _axpy(y, h, d):
    return tuple(a + h * b for a, b in zip(y, d, strict=True))


def _fast_chunk(plan: _Plan, base: tuple, values: dict):
    """Metrics of a chunk of points (the local shard): the fast engine.

    One while loop over the whole chunk (condition: any member still running), so
    only the small per-member state is selected each iteration. Each step integrates
    the drive's vector field with the solver's tableau and carries the running peaks
    (``peaks.py``) or writes the interpolant at the sample times into a per-member
    buffer, observed after the loop as :func:`~difffun.simulate` does.
    """
    n_lanes = next(iter(values.values())).shape[0] if values else 1
    loop = _FastLoop(plan, base, n_lanes)
    S, y0 = jax.vmap(loop.lane_init, axis_name="lane")(values)
    T0 = {
        "t": jnp.asarray(0.0),
        "next_k": jnp.asarray(1, jnp.int32),
        "fresh": jnp.asarray(False),
        "steps": jnp.asarray(0, jnp.int32),
    }
    if not loop.shared:
        T0 = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n_lanes,)), T0)
    width = loop.n_s + loop.slots
    buf = tuple(jnp.zeros((n_lanes, width)).at[:, 0].set(a) for a in y0)
    buf = buf if loop.slots else ()
    t_axes = None if loop.shared else 0
    step = jax.vmap(
        loop.adaptive_step if loop.adaptive else loop.fixed_step,
        in_axes=(0, 0, t_axes),
        out_axes=(0, t_axes, 0, 0),
        axis_name="lane",
    )

    def cond(carry):
        S, T, _ = carry
        return jnp.any(loop.running(S, T))

    def body(carry):
        return loop.iterate(step, values, *carry)

    S, T, buf = jax.lax.while_loop(cond, body, (S, T0, buf))
    return jax.vmap(loop.lane_metrics, axis_name="lane")(values, S, buf)


class _FastLoop:
    """The pieces of the fast engine's loop over one chunk (used while tracing).

    Per member (under ``vmap`` over the chunk's points): :meth:`lane_init` (state,
    FSAL derivative, first step), :meth:`adaptive_step` / :meth:`fixed_step` (one
    step: :meth:`stages`, the error :meth:`_control`, the sample rows), and
    :meth:`lane_metrics` (observe the samples, reduce). Over the chunk:
    :meth:`running` and :meth:`iterate` (one iteration of the while loop).
    A member's failure is a :class:`~difffun.RESULTS` member (``S["status"]``).
    """

    def __init__(self, plan: _Plan, base: tuple, n_lanes: int):
        opts = plan.options
        self.plan, self.base, self.n_lanes = plan, base, n_lanes
        self.opts = opts
        self.solver = opts.solver
        self.duration = plan.duration
        self.n_s = plan.n_samples
        self.ts = jnp.linspace(0.0, plan.duration, plan.n_samples)
        self.slots = _slots(plan)
        self.shared = _shared_time(plan)
        self.adaptive = opts.fixed_dt is None
        self.a_tab, self.b_tab, self.e_tab, self.c_tab = _tableau(self.solver)
        if self.adaptive:  # diffrax's controller, as every solve's (an I-controller)
            self.controller = step_controller(opts)
            assert self.controller.pcoeff == 0 and self.controller.dcoeff == 0
            self.error_order = self.solver.error_order(
                diffrax.ODETerm(lambda t, y, args: y))
        self.fdt = None if self.adaptive else float(opts.fixed_dt)
        # Peaks along the steps (plan.along_steps): their state and refinement.
        self.peaks = StepPeaks(plan.metrics, self) if plan.along_steps else None

    # ---- the pieces of a step

    def ends_of(self, lane: _Lane):
        """The lane's breakpoints and the end of the run."""
        breaks = jnp.clip(lane.drive.breakpoints(lane.v0), 0.0, self.duration)
        return jnp.concatenate([breaks, jnp.asarray([self.duration])])

    def segment_end(self, ends, t):
        """The first breakpoint (or the end of the run) strictly after t."""
        return jnp.min(jnp.where(ends > t, ends, self.duration))

    def stages(self, lane, t, y, f_first, h, t_limit):
        """The Runge–Kutta stages of a step of size ``h``, the new state and, with
        peaks along the steps, the last stage's time, state and drive
        :class:`Motion` (the FSAL stage, at the new state; its time t + h clipped to
        ``t_limit``, the step end up to the last bit where the step was clipped),
        evaluated with its field (``field_and_motion``), else ``None``."""
        ks, end = [f_first], None
        for i, row in enumerate(self.a_tab):
            yi = _axpy(y, h, _lincomb(row, ks))
            ti = jnp.minimum(t + self.c_tab[i] * h, t_limit)
            if self.peaks is not None and i == len(self.a_tab) - 1:
                k, m = lane.field_and_motion(ti, yi)
                ks.append(k)
                end = (ti, yi, m)
            else:
                ks.append(lane.field(ti, yi))
        return ks, _axpy(y, h, _lincomb(self.b_tab, ks)), end

    def fresh_f(self, lane, fresh, t, y, S):
        """The FSAL derivative and (peaks along the steps) the signals at the step's
        start, evaluated again after a breakpoint (the right limit), only on
        iterations where some member of the chunk needs it."""
        need = jax.lax.pmax(fresh.astype(jnp.int32), "lane") > 0
        kept = (S["f"], S.get("signals"))

        def again():
            f = tuple(
                jnp.where(fresh, a, b)
                for a, b in zip(lane.field(t, y), S["f"], strict=True)
            )
            if self.peaks is None:
                return f, None
            return f, self.peaks.fresh(lane, fresh, t, y, f, S)

        return jax.lax.cond(need, again, lambda: kept)

    def advance_peaks(self, lane, S, sig0, times, step, accept) -> dict:
        """The peaks' state entries after a step (none without peaks along steps)."""
        if self.peaks is None:
            return {}
        return self.peaks.advance(lane, S, sig0, *times, *step, accept)

    def sample_rows(self, t0, t1, h, y, y1, ks, next_k):
        """The dense interpolant at ts[next_k], ..., ts[next_k + slots - 1] and how
        many of those lie in (t0, t1]."""
        n_s = self.n_s
        interp = self.solver.interpolation_cls(
            t0=t0, t1=t1, y0=y, y1=y1, k=k_stack(h, ks))
        idx = next_k + jnp.arange(self.slots)
        tk = self.ts[jnp.minimum(idx, n_s - 1)]
        rows = jax.vmap(interp.evaluate)(tk)
        count = jnp.sum(((idx < n_s) & (tk <= t1)).astype(jnp.int32))
        return rows, count

    # ---- initial state, per member

    def lane_init(self, v):
        """(state dict, initial state) of one member."""
        lane = _lane(self.plan, self.base, v)
        y0 = tuple(lane.drive.initial_state(lane.p, lane.st, lane.v0))
        f0 = lane.field(jnp.asarray(0.0), y0)
        S = {
            "y": y0,
            "f": f0,
            "accepted": jnp.asarray(0, jnp.int32),
            "status": RESULTS.successful,
        }
        if self.peaks is not None:
            S.update(self.peaks.initial(lane, y0, f0))
        if self.adaptive:
            S["dt"] = (
                self._first_step(lane, y0)
                if self.opts.dt0 is None
                else jnp.asarray(self.opts.dt0, float)
            )
        return S, y0

    def _first_step(self, lane, y0):
        """Initial step: the controller's own choice (Hairer, Nørsett & Wanner)."""
        term = diffrax.ODETerm(lambda t, y, args: lane.field(t, y))
        t1, _ = self.controller.init(
            term, 0.0, self.duration, y0, None, None,
            lambda term, t, y, args: term.vf(t, y, args), self.error_order)
        return jnp.asarray(t1, float)

    # ---- one step, per member

    def _control(self, t, h, dt, clipped, y, y1, ks):
        """The controller's verdict on a step: (accepted, finite, next step size).

        diffrax's ``PIDController.adapt_step_size`` on the step's embedded error. An
        I-controller keeps no memory between steps, so its initial state is passed
        each time (asserted in ``__init__``). Two rules of this loop on top: a step
        with non-finite values shrinks by 0.2, and a step shortened to land on a
        breakpoint or a sample does not shrink the next one.
        """
        y_error = tuple(h * e for e in _lincomb(self.e_tab, ks))
        state = (jnp.asarray(1.0), jnp.asarray(1.0), False)
        keep, t0n, t1n, _, _, _ = self.controller.adapt_step_size(
            t, t + h, y, y1, None, y_error, self.error_order, state)
        finite = jnp.all(jnp.isfinite(jnp.stack([*y1, *y_error])))
        accept = finite & keep
        dt_next = jnp.where(finite, t1n - t0n, 0.2 * h)
        dt_next = jnp.where(accept & clipped, jnp.maximum(dt_next, dt), dt_next)
        return accept, finite, dt_next

    def adaptive_step(self, v, S, T):
        """One adaptive step of one member: (S, T, sample rows, accepted)."""
        lane = _lane(self.plan, self.base, v)
        n_s, ts, slots, duration = self.n_s, self.ts, self.slots, self.duration
        t, y, dt, next_k = T["t"], S["y"], S["dt"], T["next_k"]
        f_first, sig0 = self.fresh_f(lane, T["fresh"], t, y, S)
        seg = self.segment_end(self.ends_of(lane), t)
        lim = seg
        if slots:  # at most `slots` samples per step
            last = next_k + slots - 1
            lim = jnp.where(
                last < n_s, jnp.minimum(seg, ts[jnp.minimum(last, n_s - 1)]), seg
            )
        clipped = dt >= lim - t
        h = jnp.where(clipped, lim - t, dt)
        t1 = jnp.where(clipped, lim, t + h)
        ks, y1, end = self.stages(
            lane, t, y, f_first, h, jnp.nextafter(seg, -jnp.inf))
        accept, finite, dt_next = self._control(t, h, dt, clipped, y, y1, ks)
        steps = T["steps"] + 1
        status = RESULTS.where(
            ~accept & (t + dt_next <= t),
            RESULTS.where(finite, RESULTS.dt_min_reached, RESULTS.nonfinite),
            RESULTS.successful,
        )
        status = RESULTS.where(
            (status == RESULTS.successful)
            & (steps >= self.opts.max_steps)
            & ~(accept & (t1 >= duration)),
            RESULTS.max_steps_reached,
            status,
        )
        rows, count = (
            self.sample_rows(t, t1, h, y, y1, ks, next_k) if slots else ((), 0)
        )
        S_new = {
            "y": tuple(jnp.where(accept, a, b) for a, b in zip(y1, y, strict=True)),
            "f": tuple(
                jnp.where(accept, a, b) for a, b in zip(ks[-1], f_first, strict=True)
            ),
            "dt": dt_next,
            "accepted": S["accepted"] + accept.astype(jnp.int32),
            "status": status,
            **self.advance_peaks(
                lane, S, sig0, (t, t1, end), (y, y1, ks), accept),
        }
        T_new = {
            "t": jnp.where(accept, t1, t),
            "next_k": (next_k + jnp.where(accept, count, 0)).astype(jnp.int32),
            "fresh": accept & clipped & (t1 == seg) & (seg < duration),
            "steps": steps,
        }
        return S_new, T_new, rows, accept

    def fixed_step(self, v, S, T):
        """One constant step of one member: (S, T, sample rows, True)."""
        lane = _lane(self.plan, self.base, v)
        fdt, duration = self.fdt, self.duration
        t, y, next_k = T["t"], S["y"], T["next_k"]
        f_first, sig0 = self.fresh_f(lane, T["fresh"], t, y, S)
        seg = self.segment_end(self.ends_of(lane), t)
        # Land on a breakpoint instead of leaving a sliver shorter than 1e-9 dt.
        clipped = fdt * (1 + 1e-9) >= seg - t
        h = jnp.where(clipped, seg - t, fdt)
        t1 = jnp.where(clipped, seg, t + h)
        ks, y1, end = self.stages(
            lane, t, y, f_first, h, jnp.nextafter(seg, -jnp.inf))
        finite = jnp.all(jnp.stack([jnp.isfinite(a) for a in y1]))
        ok = S["status"] == RESULTS.successful
        steps = T["steps"] + 1
        status = RESULTS.where(ok & ~finite, RESULTS.nonfinite, S["status"])
        status = RESULTS.where(
            (status == RESULTS.successful)
            & (steps >= self.opts.max_steps)
            & (t1 < duration),
            RESULTS.max_steps_reached,
            status,
        )
        rows, count = (
            self.sample_rows(t, t1, h, y, y1, ks, next_k) if self.slots else ((), 0)
        )
        S_new = {
            "y": y1,
            "f": tuple(ks[-1]),
            "status": status,
            "accepted": S["accepted"]
            + (status == RESULTS.successful).astype(jnp.int32),
            **self.advance_peaks(
                lane, S, sig0, (t, t1, end), (y, y1, ks), jnp.asarray(True)),
        }
        T_new = {
            "t": t1,
            "next_k": (next_k + count).astype(jnp.int32),
            "fresh": clipped & (seg < duration),
            "steps": steps,
        }
        return S_new, T_new, rows, jnp.asarray(True)

    # ---- the loop over the chunk

    def running(self, S, T):
        """Which members still step."""
        t = T["t"]
        if self.adaptive:
            return (t < self.duration) & (S["status"] == RESULTS.successful)
        return (t < self.duration) & (T["steps"] < self.opts.max_steps)

    def iterate(self, step, values, S, T, buf):
        """One iteration of the while loop: step every member, write its samples,
        keep the new state of the members still running."""
        active = self.running(S, T)
        if self.shared:
            active = jnp.broadcast_to(active, (self.n_lanes,))
        S_new, T_new, rows, _ = step(values, S, T)
        if self.slots:
            buf = self._write_rows(buf, rows, active, T["next_k"])

        def keep(new, old):
            return jnp.where(
                active.reshape(active.shape + (1,) * (new.ndim - 1)), new, old
            )

        # The FSAL derivative and the signals at a step's start are read only by the
        # member's next step, and a member that stops running never steps again: not
        # kept (kept, they stay live across fresh_f's conditional, which then copies
        # them every iteration).
        S = {k: v if k in ("f", "signals") else jax.tree_util.tree_map(keep, v, S[k])
             for k, v in S_new.items()}
        T = T_new if self.shared else jax.tree_util.tree_map(keep, T_new, T)
        return S, T, buf

    def _write_rows(self, buf, rows, active, next_k):
        """Write a step's sample rows into the per-member buffers."""
        if self.shared:
            # One window for everybody: a plain in-place dynamic-update-slice.
            return tuple(
                jax.lax.dynamic_update_slice(b, r, (jnp.int32(0), next_k))
                for b, r in zip(buf, rows, strict=True)
            )
        # Finished members write into the spare rows past the samples.
        start = jnp.where(active, next_k, self.n_s)
        return tuple(
            jax.vmap(lambda bi, ri, si: jax.lax.dynamic_update_slice(bi, ri, (si,)))(
                b, r, start
            )
            for b, r in zip(buf, rows, strict=True)
        )

    # ---- metrics, per member

    def lane_metrics(self, v, S, buf):
        """The metrics, ``status`` code and ``num_steps`` of one member."""
        lane = _lane(self.plan, self.base, v)
        ok = S["status"] == RESULTS.successful
        if self.slots:
            ys = tuple(b[: self.n_s] for b in buf)
            sampled = _observe(lane.drive, lane.p, lane.st, lane.v0, self.ts, ys)
            maxima = _sample_maxima(sampled, self.plan.metrics)
        else:  # peaks along the steps or stop distances only: the final state
            sampled = _final_signals(lane, S["y"], self.duration)
            maxima = {} if self.peaks is None else self.peaks.refine(lane, S)
        ms = objectives.finish_metrics(
            maxima,
            sampled,
            self.plan.metrics,
            (sampled.car1_final_speed, sampled.car2_final_speed),
        )
        out = {k: jnp.where(ok, ms[k], jnp.nan) for k in self.plan.metrics}
        out["status"] = _status_code(S["status"])
        out["num_steps"] = S["accepted"]
        return out
