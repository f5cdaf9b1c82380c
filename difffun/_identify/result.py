"""What identify returns: the result, its JSON document and summary, and its figure."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from .._plant.params import PARAM_UNITS


class IdentifiabilityWarning(UserWarning):
    """The information matrix is ill-conditioned: some fitted parameters (or
    combinations) are not determined by the logs."""


@dataclasses.dataclass(frozen=True, eq=False)
class IdentificationResult:
    """What :func:`identify` found.

    Attributes:
        names: the fitted parameters, in order.
        estimates: name -> estimate (SI units).
        std_errors: name -> standard error (linearised, from the Gauss–Newton
            covariance; scaled by the residual variance when any noise level was
            estimated).
        ci95: name -> (low, high), the 95% confidence interval. For a parameter fitted
            in log coordinates it is exp(log p̂ ± 1.96 se_log), so it stays positive.
        correlation: correlation matrix of the estimates (same order as ``names``).
        covariance: covariance matrix of the estimates, SI units.
        rms_residuals: experiment -> channel -> RMS of fitted − measured (SI units).
        noise: experiment -> channel -> the standard deviation that weighted the
            channel (given, or estimated from the residuals).
        noise_estimated: whether any channel's noise was estimated.
        converged: whether the optimiser met its convergence test.
        iterations: Levenberg–Marquardt iterations (trial steps, over every start).
        wall_time_s: time of the whole fit, s (compilation included).
        objective: the minimised negative log-likelihood (up to a constant):
            ‖r‖²/(2σ²) per channel of given σ, (dof/2)·log(‖r‖²) per channel whose σ
            is estimated (profiled out).
        condition_number: of the information matrix scaled to unit diagonal.
        warnings: identifiability and convergence warnings, as sentences.
        message: why the optimiser stopped.
        initial: name -> starting guess.
        experiments: experiment names (from the logs).
        params: per experiment, its parameters with the estimates in.
        fits: per experiment, ``{"t": times, channel: (measured, fitted)}`` (fitted
            position channels include their profiled offset).
        input_smoothing: per experiment, how the input was rebuilt (channel, λ, RMS
            of spline − samples, effective degrees of freedom).
        starts: per start, its starting values, estimate, final objective and
            whether it converged.
        singular: whether the (marginal) information matrix of the fitted parameters
            is singular (a zero diagonal, or a condition number above
            ``SINGULAR_LIMIT``): some direction is not determined by the logs.
        unidentifiable: the parameters with a component in such a direction: their
            standard errors are ``inf``, their intervals unbounded and their
            correlations NaN (no finite pseudo-inverse value is reported).
        nan_correlations: the pairs (a, b) whose correlation is undefined (NaN in
            ``correlation``, null in JSON).
    """

    names: tuple
    estimates: dict
    std_errors: dict
    ci95: dict
    correlation: np.ndarray
    covariance: np.ndarray
    rms_residuals: dict
    noise: dict
    noise_estimated: bool
    converged: bool
    iterations: int
    wall_time_s: float
    objective: float
    condition_number: float
    warnings: tuple
    message: str
    initial: dict
    experiments: tuple
    params: tuple
    fits: tuple
    input_smoothing: dict
    starts: tuple
    singular: bool = False
    unidentifiable: tuple = ()
    nan_correlations: tuple = ()

    def to_json(self) -> dict:
        """The JSON document of ``difffun identify`` (result.json)."""
        return {
            "estimates": dict(self.estimates),
            "std_errors": dict(self.std_errors),
            "ci95": {k: list(v) for k, v in self.ci95.items()},
            "correlation": np.asarray(self.correlation).tolist(),
            "rms_residuals": self.rms_residuals,
            "converged": bool(self.converged),
            "iterations": int(self.iterations),
            "wall_time_s": float(self.wall_time_s),
            "names": list(self.names),
            "initial": dict(self.initial),
            "noise": self.noise,
            "noise_estimated": bool(self.noise_estimated),
            "objective": float(self.objective),
            "condition_number": float(self.condition_number),
            "warnings": list(self.warnings),
            "message": self.message,
            "input_smoothing": self.input_smoothing,
            "starts": list(self.starts),
            "singular": bool(self.singular),
            "unidentifiable": list(self.unidentifiable),
            "nan_correlations": [list(p) for p in self.nan_correlations],
            "units": {k: PARAM_UNITS[k] for k in self.names},
        }

    def summary(self) -> str:
        """A small table: estimate, standard error and 95% interval per parameter."""
        lines = [
            f"{'parameter':20s} {'estimate':>13s} {'std error':>11s}   95% interval"
        ]
        for k in self.names:
            lo, hi = self.ci95[k]
            lines.append(
                f"{k:20s} {self.estimates[k]:13.6g} {self.std_errors[k]:11.3g}   "
                f"[{lo:.6g}, {hi:.6g}] {PARAM_UNITS[k]}"
            )
        state = "converged" if self.converged else "NOT CONVERGED"
        lines.append(
            f"{state} after {self.iterations} iterations in {self.wall_time_s:.2f} s "
            f"({self.message})"
        )
        lines.extend(f"warning: {w}" for w in self.warnings)
        return "\n".join(lines)


def _per_log(logs, setup, blocks, state, sigmas, theta, mode, estimates):
    """Per log: RMS residuals and noise levels per channel, measured vs fitted,
    parameters with the estimates in, and how its input was rebuilt."""
    meta, data = setup.meta, setup.data
    rms, noise_used, fits, final_params, smoothing_info = {}, {}, [], [], {}
    for k_log, log in enumerate(logs):
        idxs = [i for i, m in enumerate(meta) if m["group"] == k_log]
        m0 = meta[idxs[0]]
        count = sum(meta[i]["n"] for i in idxs)
        ss = sum(np.sum(state["r"][i] ** 2, axis=1) for i in idxs)
        rms[m0["name"]] = {
            c: float(np.sqrt(ss[j] / count)) for j, c in enumerate(m0["channels"])
        }
        noise_used[m0["name"]] = {
            c: float(sigmas[idxs[0]][j]) for j, c in enumerate(m0["channels"])
        }
        fits.append(_fitted(log, idxs, meta, state))
        final_params.append(data[idxs[0]].params.replace(**estimates))
        info = dict(m0["smoothing"])
        corr_ss = sum(
            _correction_ss(data[i], meta[i], blocks[i], theta, mode) for i in idxs
        )
        info["correction_rms"] = float(np.sqrt(corr_ss / count))
        smoothing_info[m0["name"]] = info
    return rms, noise_used, fits, final_params, smoothing_info


def _fitted(log, idxs, meta, state):
    """``{"t": times, channel: (measured, fitted)}`` over the log's windows."""
    m0 = meta[idxs[0]]
    fitted = {"t": log.t}
    for j, c in enumerate(m0["channels"]):
        meas = log[c]
        pred = np.empty(meas.shape)
        for i in idxs:
            a, b, first = meta[i]["window"] or (0, meas.shape[0] - 1, 0)
            part = state["pred"][i][j][first - a :]
            if m0["offsets"][j]:
                part = part + np.mean(meas[first : b + 1] - part)
            pred[first : b + 1] = part
        fitted[c] = (meas, pred)
    return fitted


def _correction_ss(data, m, block, theta, mode) -> float:
    """Sum of squares of one experiment's fitted input correction at its samples."""
    a, _ = block
    kc = m["n_input_corr"]
    if not kc:
        return 0.0
    basis = np.asarray(data.input_corr)[1 if mode == "capstan" else 0]
    w = m["window"]
    basis = basis[w[2] - w[0] :] if w else basis
    return float(np.sum((basis @ (theta[a : a + kc] * m["corr_unit"])) ** 2))


def _result(coords, problem, fitted, stats, t_start) -> IdentificationResult:
    """The result of :func:`identify` from the fit and its statistics."""
    logs, names, setup, blocks, objective, mode, any_estimated = problem
    theta, state, converged, message, iterations, start_log = fitted
    values, se, cov, corr, ci, cond, notes, singular = stats
    fit = coords.fit
    if not converged:
        notes.append(f"the fit did not converge: {message}")
    estimates = {k: float(v) for k, v in zip(fit, values, strict=True)}
    rms, noise_used, fits, final_params, smoothing_info = _per_log(
        logs, setup, blocks, state, objective.sigmas(state), theta, mode, estimates
    )
    return IdentificationResult(
        names=fit,
        estimates=estimates,
        std_errors={k: float(v) for k, v in zip(fit, se, strict=True)},
        ci95=ci,
        correlation=corr,
        covariance=cov,
        rms_residuals=rms,
        noise=noise_used,
        noise_estimated=any_estimated,
        converged=bool(converged),
        iterations=int(iterations),
        wall_time_s=time.perf_counter() - t_start,
        objective=float(objective.value(state)),
        condition_number=cond,
        warnings=tuple(notes),
        message=message,
        initial=coords.guess,
        experiments=tuple(names),
        params=tuple(final_params),
        fits=tuple(fits),
        input_smoothing=smoothing_info,
        starts=tuple(start_log),
        singular=singular["singular"],
        unidentifiable=singular["unidentifiable"],
        nan_correlations=singular["nan_correlations"],
    )
