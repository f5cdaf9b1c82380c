"""The joint objective of every experiment and its minimisation: the evaluator, the
negative log-likelihood with profiled noise levels, the block-arrow information
matrix of windowed logs, and Levenberg–Marquardt."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from .residuals import _residuals_and_jacobian


class _Evaluator:
    """Every experiment at the joint θ = (shared physical coordinates, experiment 1's
    input correction, experiment 2's, ...). Experiment i depends on the physical block
    and on its own correction only.

    Returns a state ``(r, grad, info, ok, preds)`` with, per experiment, the
    per-channel residuals (channels, n), gradients (channels, P_i) and information
    (channels, P_i, P_i).
    """

    def __init__(self, data, structs, n_fit, blocks):
        self.data = data
        self.structs = structs
        self.n_fit = n_fit
        self.blocks = blocks  # per experiment: (start, stop) of its correction in θ
        # Outputs at θ = 0 computed while the experiments were set up (the windows
        # of a long log, whose start states chain): used once, by the first call.
        self.at_zero = {}
        self.last = None  # (θ, state) of the latest call: a repeated θ is not re-run

    def indices(self, i):
        a, b = self.blocks[i]
        return np.r_[0 : self.n_fit, a:b]

    def __call__(self, theta):
        # Dispatch every experiment before reading any result back: JAX runs them
        # asynchronously, so independent experiments can overlap on the cores.
        theta = np.asarray(theta, dtype=float)
        if self.last is not None and np.array_equal(self.last[0], theta):
            return self.last[1]
        zero = not np.any(theta)
        pending = [
            self.at_zero[i]
            if zero and i in self.at_zero
            else _residuals_and_jacobian(
                jnp.asarray(theta[self.indices(i)], dtype=float), d, s
            )
            for i, (d, s) in enumerate(zip(self.data, self.structs, strict=True))
        ]
        self.at_zero = {}
        out = {"r": [], "grad": [], "info": [], "pred": []}
        ok = True
        for r, g, h, ok_i, pred, _ in pending:
            for key, val in (("r", r), ("grad", g), ("info", h), ("pred", pred)):
                out[key].append(np.asarray(val))
            ok = ok and bool(ok_i) and bool(np.all(np.isfinite(out["r"][-1])))
        out["ok"] = ok
        self.last = (theta.copy(), out)
        return out


class _Objective:
    """The negative log-likelihood, with each estimated noise level profiled out.

    A channel with a given σ contributes ‖r‖²/(2σ²); a channel whose σ is estimated
    contributes (dof/2)·log‖r‖², its value at the maximum-likelihood σ² = ‖r‖²/dof.
    The Gauss–Newton weights at θ are then 1/σ² (the current estimate for the
    estimated channels): iteratively reweighted least squares inside the LM loop.
    """

    def __init__(self, evaluator, meta, n_theta):
        self.ev = evaluator
        self.meta = meta
        self.n_theta = n_theta
        # The windows of one log share its noise levels (pooled over the windows).
        self.groups = [m.get("group", i) for i, m in enumerate(meta)]
        self.group_dof = {}
        for g, m in zip(self.groups, meta, strict=True):
            self.group_dof[g] = self.group_dof.get(g, 0.0) + m["dof"]

    def sigmas(self, state):
        pooled = {}
        for g, r in zip(self.groups, state["r"], strict=True):
            pooled[g] = pooled.get(g, 0.0) + np.sum(r**2, axis=1)
        out = []
        for g, m in zip(self.groups, self.meta, strict=True):
            est = np.sqrt(pooled[g] / self.group_dof[g])
            floor = 1e-12 * np.maximum(m["spread"], 1e-300)
            out.append(np.where(m["estimated"], np.maximum(est, floor), m["sigma"]))
        return out

    def value(self, state):
        if not state["ok"]:
            return math.inf
        total = 0.0
        for m, r, sig in zip(self.meta, state["r"], self.sigmas(state), strict=True):
            ss = np.sum(r**2, axis=1)
            est = m["estimated"]
            total += float(np.sum(ss[~est] / (2 * m["sigma"][~est] ** 2)))
            total += float(np.sum(m["dof"][est] * np.log(sig[est])))
        return total

    def gauss_newton(self, state):
        """(gradient, information, weighted residual sum of squares) at the state.

        The information is a dense matrix, or (more than ``_DENSE_LIMIT`` unknowns:
        the windows of long logs) an :class:`_Arrow`, its block-arrow form."""
        g = np.zeros(self.n_theta)
        wss = 0.0
        n_fit = self.ev.n_fit
        dense = self.n_theta <= _DENSE_LIMIT
        if dense:
            H = np.zeros((self.n_theta, self.n_theta))
        else:
            A = np.zeros((n_fit, n_fit))
            blocks = []
        for i, sig in enumerate(self.sigmas(state)):
            w = 1.0 / sig**2
            idx = self.ev.indices(i)
            g[idx] += np.einsum("c,cp->p", w, state["grad"][i])
            Hi = np.einsum("c,cpq->pq", w, state["info"][i])
            if dense:
                H[np.ix_(idx, idx)] += Hi
            else:
                a, b = self.ev.blocks[i]
                A += Hi[:n_fit, :n_fit]
                blocks.append((a, b, Hi[:n_fit, n_fit:], Hi[n_fit:, n_fit:]))
            wss += float(np.sum(w * np.sum(state["r"][i] ** 2, axis=1)))
        if not dense:
            H = _Arrow(n_fit, self.n_theta, A, blocks)
        return g, H, wss


#: Above this many unknowns the information matrix is kept in block-arrow form.
_DENSE_LIMIT = 1500


class _Arrow:
    """A symmetric block-arrow matrix: the physical block A (n_fit, n_fit), and per
    experiment (window) its nuisance block C_i and coupling B_i (n_fit, m_i); the
    nuisance blocks of different experiments do not couple. Solves by the Schur
    complement on the physical block, O(Σ m_i³) instead of O((Σ m_i)³)."""

    def __init__(self, n_fit, n, A, blocks):
        self.n_fit, self.n, self.A, self.blocks = n_fit, n, A, blocks

    def diag(self):
        d = np.zeros(self.n)
        d[: self.n_fit] = np.diag(self.A)
        for a, b, _, C in self.blocks:
            d[a:b] = np.diag(C)
        return d

    def __matmul__(self, x):
        x = np.asarray(x)
        n = self.n_fit
        out = np.zeros(self.n)
        out[:n] = self.A @ x[:n]
        for a, b, B, C in self.blocks:
            out[:n] += B @ x[a:b]
            out[a:b] = B.T @ x[:n] + C @ x[a:b]
        return out

    def _inv(self, C, exact):
        return np.linalg.inv(C) if exact else np.linalg.pinv(C)

    def marginal(self, add=None, exact=False):
        """A − Σ B_i C_i⁻¹ B_iᵀ (pseudo-inverse unless ``exact``), with an optional
        diagonal ``add`` (length n) on the whole matrix first."""
        n = self.n_fit
        S = self.A.copy()
        if add is not None:
            S[np.diag_indices(n)] += add[:n]
        for a, b, B, C in self.blocks:
            if add is not None:
                C = C + np.diag(add[a:b])
            S -= B @ self._inv(C, exact) @ B.T
        return S

    def solve(self, g, add=None, exact=True):
        """x with (H + diag(add)) x = g; least squares on singular blocks unless
        ``exact``."""
        n = self.n_fit
        S = self.A.copy()
        rhs = g[:n].copy()
        if add is not None:
            S[np.diag_indices(n)] += add[:n]
        parts = []
        for a, b, B, C in self.blocks:
            if add is not None:
                C = C + np.diag(add[a:b])
            Ci = self._inv(C, exact)
            X = Ci @ np.column_stack([B.T, g[a:b]])
            S -= B @ X[:, :n]
            rhs -= B @ X[:, n]
            parts.append((a, b, X))
        if exact:
            x_phys = np.linalg.solve(S, rhs)
        else:
            x_phys = np.linalg.lstsq(S, rhs, rcond=None)[0]
        x = np.zeros(self.n)
        x[:n] = x_phys
        for a, b, X in parts:
            x[a:b] = X[:, n] - X[:, :n] @ x_phys
        return x


def _diag_of(H):
    return H.diag() if isinstance(H, _Arrow) else np.diag(H)


def _lstsq(H, g):
    if isinstance(H, _Arrow):
        return H.solve(g, exact=False)
    return np.linalg.lstsq(H, g, rcond=None)[0]


def _solve_damped(H, add, g):
    if isinstance(H, _Arrow):
        return H.solve(g, add=add, exact=True)
    return np.linalg.solve(H + np.diag(add), g)


def _levenberg_marquardt(
    obj: _Objective, theta, lower, upper, n_dof, *, max_iterations, step_tol=1e-3
):
    """Minimise the objective with box bounds by projection (Nielsen's damping update).

    Converged when the Gauss–Newton step is shorter than ``step_tol`` standard errors
    (its length in the metric of the information matrix, scaled by the residual
    variance), or when no step decreases the objective while the Gauss–Newton step is
    below 1% of a standard error (the ODE solver's precision). Returns
    (θ, state, iterations, converged, message).
    """
    state = obj.ev(theta)
    if not state["ok"]:
        return theta, state, 0, False, "the model cannot be run at the starting point"
    value = obj.value(state)
    mu, nu = 1e-3, 2.0
    it = 0
    while True:
        g, H, wss = obj.gauss_newton(state)
        s2 = max(wss / max(n_dof, 1), 1e-300)
        step_gn = -_lstsq(H, g)
        length2 = float(step_gn @ (H @ step_gn)) / s2
        if length2 < step_tol**2:
            return theta, state, it, True, "Gauss-Newton step below tolerance"
        if it >= max_iterations:
            return theta, state, it, False, "iteration limit reached"
        dH = _diag_of(H)
        d = np.maximum(dH, 1e-12 * max(np.max(dH), 1e-300))
        step = -_solve_damped(H, mu * d, g)
        trial = np.clip(theta + step, lower, upper)
        step = trial - theta
        it += 1
        new = obj.ev(trial)
        value_new = obj.value(new)
        predicted = -(g @ step + 0.5 * step @ (H @ step))
        rho = (value - value_new) / predicted if predicted > 0 else -1.0
        if math.isfinite(value_new) and rho > 1e-4:
            theta, state, value = trial, new, value_new
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
        else:
            if length2 < 1e-4:
                return (
                    theta,
                    state,
                    it,
                    True,
                    "no further decrease at the solver's precision",
                )
            mu *= nu
            nu *= 2.0
            if mu > 1e12:
                # No step decreases the cost: the remaining Gauss–Newton step is
                # below what the solver's precision resolves in the objective (a
                # long log sums the solver's error over many samples). Converged
                # if the fitted parameters' own step (in their marginal metric,
                # the nuisance coordinates integrated out) is below 10% of a
                # standard error; the message gives its size.
                n_fit = obj.ev.n_fit
                phys = step_gn[:n_fit]
                S = _marginal_information(H, n_fit)
                phys_len = math.sqrt(max(float(phys @ S @ phys) / s2, 0.0))
                if phys_len < 0.1:
                    return (
                        theta,
                        state,
                        it,
                        True,
                        "no further decrease at the solver's precision (remaining "
                        f"step {100 * phys_len:.2g}% of a standard error)",
                    )
                return theta, state, it, False, "no step decreases the cost: stuck"


def _marginal_information(H_full, n_fit):
    """Information on the physical coordinates with the nuisance ones (input
    corrections) integrated out: the Schur complement A − B C⁺ Bᵀ."""
    if isinstance(H_full, _Arrow):
        return H_full.marginal()
    H_full = np.asarray(H_full)
    if H_full.shape[0] == n_fit:
        return H_full
    A = H_full[:n_fit, :n_fit]
    B = H_full[:n_fit, n_fit:]
    C = H_full[n_fit:, n_fit:]
    return A - B @ np.linalg.pinv(C) @ B.T


def _start_points(n_theta, coords, starts, start_spread, seed):
    """The guess, then random physical starts (corrections start at zero)."""
    rng = np.random.default_rng(seed)
    theta0s = [np.zeros(n_theta)]
    for _ in range(starts - 1):
        th = np.zeros(n_theta)
        for j in range(len(coords.fit)):
            span = (
                math.log(start_spread) if coords.logscale[j] else (start_spread - 1.0)
            )
            th[j] = rng.uniform(max(coords.lower[j], -span), min(coords.upper[j], span))
        theta0s.append(th)
    return theta0s


def _multistart(objective, theta0s, bounds, n_dof, max_iterations, coords):
    """Levenberg–Marquardt from every start; the best converged start wins.
    Returns (θ, state, converged, message, iterations, per-start log)."""
    lower, upper = bounds
    iterations, start_log, best = 0, [], None
    for th0 in theta0s:
        th, state, its, conv, msg = _levenberg_marquardt(
            objective, th0, lower, upper, n_dof, max_iterations=max_iterations
        )
        iterations += its
        value = objective.value(state)
        start_log.append(
            {
                "start": coords.phys(th0),
                "estimate": coords.phys(th),
                "objective": value,
                "converged": bool(conv),
            }
        )
        key = (not conv, value)
        if best is None or key < best[0]:
            best = (key, th, state, conv, msg)
    _, theta, state, converged, message = best
    if not state["ok"]:
        converged = False
        message = "the model cannot be run at the final estimate"
    return theta, state, converged, message, iterations, start_log
