"""The result of a crane run, its metrics, and CSV export."""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._engine.solve import raise_if_failed
from .._errors import DifffunError
from .._io import write_csv
from ._params import CraneScenario

__all__ = [
    "CraneSolution",
    "CraneMetrics",
    "COLUMNS",
    "SIGNAL_UNITS",
    "METRIC_UNITS",
    "metrics",
    "settling_time",
    "SlackCableError",
    "check_tension",
]

#: Signal columns of a crane trajectory, in CSV order.
COLUMNS: tuple[str, ...] = (
    "t",
    "theta",
    "x",
    "l",
    "phi",
    "theta_dot",
    "x_dot",
    "l_dot",
    "phi_dot",
    "F_x",
    "tau",
    "tension",
    "H_d",
    "H",
)

#: SI unit of every column.
SIGNAL_UNITS: dict[str, str] = {
    "t": "s",
    "theta": "rad",
    "x": "m",
    "l": "m",
    "phi": "rad",
    "theta_dot": "rad/s",
    "x_dot": "m/s",
    "l_dot": "m/s",
    "phi_dot": "rad/s",
    "F_x": "N",
    "tau": "N m",
    "tension": "N",
    "H_d": "J",
    "H": "J",
}


class SlackCableError(DifffunError):
    """The cable tension went to zero or below: the cable model is invalid there."""


class CraneSolution(eqx.Module):
    """A crane trajectory sampled at ``t``, with named signals (SI units).

    Attributes:
        t: sample times, s.
        theta, x, l, phi: swing angle (rad), cart position (m), cable length (m) and
            drum angle (rad). On the rigid crane l = l0 + r φ; on the elastic one l is
            the stretched length.
        theta_dot, x_dot, l_dot, phi_dot: their rates (rad/s, m/s, m/s, rad/s).
        F_x: cart force, N. tau: drum torque, N m.
        tension: cable tension, N (positive = pulling).
        H_d: the closed-loop storage function (J): H_d = ½ pᵀM⁻¹p + V_d on the rigid
            crane, :func:`~difffun.crane.elastic_desired_energy` on the elastic one;
            NaN in open loop (no gains).
        H: the plant's energy, J (the elastic energy included on the elastic crane).
        scenario: the run's :class:`~difffun.crane.CraneScenario` (for the target).
        result: the solver's ``diffrax.RESULTS``; see :meth:`raise_if_failed`.

    Leading batch axes (from ``vmap``) are allowed on every field; :meth:`to_csv` and
    :meth:`metrics_dict` need a single run.
    """

    t: Float[Array, "... n"]
    theta: Float[Array, "... n"]
    x: Float[Array, "... n"]
    l: Float[Array, "... n"]  # noqa: E741
    phi: Float[Array, "... n"]
    theta_dot: Float[Array, "... n"]
    x_dot: Float[Array, "... n"]
    l_dot: Float[Array, "... n"]
    phi_dot: Float[Array, "... n"]
    F_x: Float[Array, "... n"]
    tau: Float[Array, "... n"]
    tension: Float[Array, "... n"]
    H_d: Float[Array, "... n"]
    H: Float[Array, "... n"]
    scenario: CraneScenario
    result: diffrax.RESULTS

    @property
    def ok(self):
        """True where the solver reached the end of the run."""
        return self.result == diffrax.RESULTS.successful

    def raise_if_failed(self) -> CraneSolution:
        """Return ``self``; raise :class:`~difffun.SimulationError` if it failed."""
        return raise_if_failed(self, self.result, "crane simulation")

    def columns(self) -> dict[str, np.ndarray]:
        """The signals as NumPy arrays, in :data:`COLUMNS` order."""
        return {name: np.asarray(getattr(self, name)) for name in COLUMNS}

    def to_csv(self, path) -> None:
        """Write :data:`COLUMNS` to ``path`` (CSV, a header, SI units), atomically."""

        cols = self.columns()
        if cols["t"].ndim != 1:
            raise DifffunError("to_csv needs a single run, not a batch; index it first")
        write_csv(path, COLUMNS, np.column_stack([cols[c] for c in COLUMNS]))

    def metrics(self) -> CraneMetrics:
        """:func:`metrics` of this run."""
        return metrics(self)


def settling_time(t, deviations, fraction: float = 0.02):
    """The 2 % settling time of several signals at once, s.

    Each row of ``deviations`` (signal − target, sampled at ``t``) gets the band
    ``fraction`` × its own largest |deviation|. The settling time is the first sample
    time after which every signal stays inside its band; ``inf`` if one is still outside
    at the last sample, 0 if none ever leaves.
    """
    dev = jnp.abs(jnp.asarray(deviations))
    band = fraction * jnp.max(dev, axis=-1, keepdims=True)
    outside = jnp.any(dev > band, axis=-2)
    index = jnp.arange(outside.shape[-1])
    last = jnp.max(jnp.where(outside, index, -1), axis=-1)
    t_next = jnp.take_along_axis(
        t, jnp.clip(last + 1, 0, outside.shape[-1] - 1)[..., None], axis=-1
    )[..., 0]
    return jnp.where(
        last < 0,
        jnp.zeros_like(t_next),
        jnp.where(last == outside.shape[-1] - 1, jnp.inf, t_next),
    )


#: Unit of every metric.
METRIC_UNITS: dict[str, str] = {
    "final_x_error": "m",
    "final_l_error": "m",
    "final_theta_error": "rad",
    "max_swing": "rad",
    "settling_time": "s",
    "peak_force": "N",
    "peak_torque": "N m",
    "min_tension": "N",
    "hd_max_increase": "J",
}


class CraneMetrics(eqx.Module):
    """Per-run figures of merit (units in :data:`METRIC_UNITS`).

    Attributes:
        final_x_error, final_l_error, final_theta_error: |x − x*|, |l − l*|, |θ| at the
            last sample (m, m, rad).
        max_swing: max |θ|, rad.
        settling_time: :func:`settling_time` of (x − x*, l − l*, θ) with a 2 % band, s.
        peak_force, peak_torque: max |F_x| (N) and max |τ| (N m).
        min_tension: the smallest cable tension, N; must stay > 0.
        hd_max_increase: the largest increase of H_d between consecutive samples (J),
            0 if H_d never increases.
    """

    final_x_error: Array
    final_l_error: Array
    final_theta_error: Array
    max_swing: Array
    settling_time: Array
    peak_force: Array
    peak_torque: Array
    min_tension: Array
    hd_max_increase: Array

    def to_dict(self) -> dict:
        """Plain Python values keyed by field name: floats for one run, lists of floats
        for a batch (``inf`` for a run that never settles)."""
        return {name: np.asarray(getattr(self, name)).tolist() for name in METRIC_UNITS}


def metrics(sol: CraneSolution) -> CraneMetrics:
    """The metrics of a run (works under ``jit`` and on batches)."""
    target = sol.scenario.target
    dx = sol.x - target[..., 0:1]
    dl = sol.l - target[..., 1:2]
    dev = jnp.stack([dx, dl, sol.theta], axis=-2)
    increase = jnp.max(jnp.diff(sol.H_d, axis=-1), axis=-1)
    return CraneMetrics(
        final_x_error=jnp.abs(dx[..., -1]),
        final_l_error=jnp.abs(dl[..., -1]),
        final_theta_error=jnp.abs(sol.theta[..., -1]),
        max_swing=jnp.max(jnp.abs(sol.theta), axis=-1),
        settling_time=settling_time(sol.t, dev),
        peak_force=jnp.max(jnp.abs(sol.F_x), axis=-1),
        peak_torque=jnp.max(jnp.abs(sol.tau), axis=-1),
        min_tension=jnp.min(sol.tension, axis=-1),
        hd_max_increase=jnp.maximum(increase, 0.0),
    )


def check_tension(sol: CraneSolution, margin=0.0) -> CraneSolution:
    """Return ``sol``; raise :class:`SlackCableError` if the tension reaches ``margin``.

    Args:
        sol: a (single or batched) run with concrete values.
        margin: the smallest acceptable tension, N.
    """
    low = float(jnp.min(sol.tension))
    if not low > margin:
        i = int(
            np.unravel_index(int(jnp.argmin(sol.tension)), np.shape(sol.tension))[-1]
        )
        t = float(np.asarray(sol.t).reshape(-1, np.shape(sol.t)[-1])[0][i])
        raise SlackCableError(
            f"cable tension falls to {low:.4g} N at t = {t:.3f} s (must stay > "
            f"{margin} N): the cable would go slack; lower the gains or the actuator "
            "limits, or start closer to the target"
        )
    return sol
