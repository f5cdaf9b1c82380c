"""Statistics of the fit (Bates & Watts 1988, ch. 2): the Gauss–Newton covariance of
the physical parameters (nuisance coordinates integrated out), standard errors,
confidence intervals, correlations and identifiability."""

from __future__ import annotations

import math
import warnings

import numpy as np

from .fit import _marginal_information
from .residuals import _values_np
from .result import IdentifiabilityWarning

_Z95 = 1.959963984540054
#: Identifiability threshold on the condition number of the scaled information matrix.
CONDITION_LIMIT = 1e6
#: Beyond this condition number (of the unit-diagonal marginal information matrix)
#: the information matrix is taken as singular: the float64 rounding of JᵀJ (about
#: 1e-16 relative) no longer separates a small eigenvalue from zero.
SINGULAR_LIMIT = 1e12


def _covariance(H_full, n_fit, s2, fit):
    """Marginal covariance of the physical coordinates, their standard errors and
    correlations, and what is singular about them.

    Where the marginal information S is regular, cov = s2·S⁻¹ (equal to the physical
    block of (JᵀJ)⁻¹). Where it is singular (a zero diagonal, or a condition number of
    the unit-diagonal S above SINGULAR_LIMIT), the parameters with a component in a
    null direction get an infinite variance and NaN covariances; the others (if
    any) keep the covariance of the regular part, which is the right one for them
    (they are orthogonal to the null space). Every NaN correlation is listed.
    """
    S = _marginal_information(H_full, n_fit)
    S = 0.5 * (S + S.T)
    d = np.diag(S).copy()
    live = np.isfinite(d) & (d > 1e-300)
    bad = set(np.flatnonzero(~live).tolist())
    cov = np.full((n_fit, n_fit), np.nan)
    idx = np.flatnonzero(live)
    if idx.size:
        dn = 1.0 / np.sqrt(d[idx])
        Ss = S[np.ix_(idx, idx)] * np.outer(dn, dn)
        if np.all(np.isfinite(Ss)):
            eig, vec = np.linalg.eigh(Ss)
            null = eig <= eig[-1] / SINGULAR_LIMIT
            keep = ~null
            inv = (vec[:, keep] / eig[keep]) @ vec[:, keep].T
            if np.any(null):
                involved = np.linalg.norm(vec[:, null], axis=1) > 1e-6
                bad |= set(idx[involved].tolist())
            cov[np.ix_(idx, idx)] = s2 * inv * np.outer(dn, dn)
        else:
            bad |= set(idx.tolist())
    bad = sorted(bad)
    for j in bad:
        cov[j, :] = np.nan
        cov[:, j] = np.nan
        cov[j, j] = math.inf
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    se = np.where(np.isnan(np.diag(cov)), math.inf, se)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    corr = np.where(np.isfinite(corr), corr, np.nan)
    for j in range(n_fit):
        if j not in bad and np.isfinite(se[j]) and se[j] > 0:
            corr[j, j] = 1.0
    nan_pairs = tuple(
        (fit[i], fit[j])
        for i in range(n_fit)
        for j in range(i + 1, n_fit)
        if np.isnan(corr[i, j])
    )
    notes = []
    names = tuple(fit[j] for j in bad)
    if names:
        notes.append(
            "the information matrix is singular: "
            + ", ".join(names)
            + (" is" if len(names) == 1 else " are")
            + " not identifiable from these logs (standard error inf, interval "
            "unbounded, correlations NaN); fix "
            + ("it" if len(names) == 1 else "some of them")
            + ", or log an experiment that determines "
            + ("it" if len(names) == 1 else "them")
        )
    if nan_pairs:
        notes.append(
            "undefined (NaN) correlations: "
            + ", ".join(f"{a}/{b}" for a, b in nan_pairs)
        )
    return (
        cov,
        se,
        corr,
        {
            "singular": bool(names),
            "unidentifiable": names,
            "nan_correlations": nan_pairs,
            "notes": notes,
        },
    )


def _identifiability(H_full, n_fit, fit, corr, se_theta):
    """Condition number of the unit-diagonal (marginal) information matrix of the
    physical parameters, and warnings."""
    notes = []
    # Marginal information: the Schur complement of the correction block.
    H = _marginal_information(H_full, n_fit)
    d = np.diag(H)
    dead = [k for k, v in zip(fit, d, strict=True) if not v > 1e-300]
    if dead:
        notes.append(
            "the logs carry no information on "
            + ", ".join(dead)
            + ": the outputs do not depend on it; fix it or log other channels"
        )
        return math.inf, notes
    dn = 1.0 / np.sqrt(d)
    Hs = H * np.outer(dn, dn)
    eig, vec = np.linalg.eigh(Hs)
    cond = float(eig[-1] / eig[0]) if eig[0] > 0 else math.inf
    if cond > CONDITION_LIMIT:
        v = vec[:, 0]
        order = np.argsort(-np.abs(v))
        involved = [fit[i] for i in order if abs(v[i]) > 0.3]
        notes.append(
            f"the information matrix is ill-conditioned (condition number {cond:.3g} > "
            f"{CONDITION_LIMIT:g}): {' and '.join(involved)} are not separately "
            "identifiable from these logs; fix one of them, or log an experiment that "
            "separates them"
        )
    elif len(fit) > 1:
        off = np.abs(corr - np.eye(len(fit)))
        off = np.where(np.isfinite(off), off, 0.0)
        i, j = np.unravel_index(np.argmax(off), off.shape)
        if off[i, j] > 0.999:
            notes.append(
                f"{fit[i]} and {fit[j]} are almost fully correlated "
                f"({corr[i, j]:+.4f}): only a combination of them is well determined"
            )
    for k, s in zip(fit, se_theta, strict=True):
        if math.isfinite(s) and s > 0.5:
            notes.append(f"{k} is poorly determined (relative standard error {s:.2g})")
    return cond, notes


def _estimates(objective, state, theta, coords, n_dof, any_estimated, warn):
    """Estimates, standard errors, covariance and 95% intervals in SI units, the
    condition number, the notes, and what is singular, at the final state."""
    fit, ref, scale, logscale = coords.fit, coords.ref, coords.scale, coords.logscale
    n_fit = len(fit)
    values = np.array(_values_np(theta[:n_fit], ref, scale, logscale))
    _, H, wss = objective.gauss_newton(state)
    s2 = wss / n_dof if any_estimated else 1.0
    cov_theta, se_theta, corr, singular = _covariance(H, n_fit, s2, fit)
    dvalue = np.array(
        [v if lg else sc for v, lg, sc in zip(values, logscale, scale, strict=True)]
    )
    with np.errstate(invalid="ignore"):  # inf · 0 where a variance is infinite
        cov = cov_theta * np.outer(dvalue, dvalue)
    se = se_theta * np.abs(dvalue)
    ci = {}
    for j, k in enumerate(fit):
        if not math.isfinite(se_theta[j]):
            ci[k] = (0.0, math.inf) if logscale[j] else (-math.inf, math.inf)
        elif logscale[j]:
            ci[k] = (
                float(values[j] * math.exp(-_Z95 * se_theta[j])),
                float(values[j] * math.exp(_Z95 * se_theta[j])),
            )
        else:
            ci[k] = (float(values[j] - _Z95 * se[j]), float(values[j] + _Z95 * se[j]))
    cond, notes = _identifiability(H, n_fit, fit, corr, se_theta)
    notes.extend(singular["notes"])
    if warn:
        for note in notes:  # stacklevel: the caller of identify
            warnings.warn(note, IdentifiabilityWarning, stacklevel=3)
    return values, se, cov, corr, ci, cond, notes, singular
