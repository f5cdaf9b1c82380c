"""Errors raised by difffun, and a check that works eagerly and under jit.

Two tiers, as in equinox: facts known before tracing (names, shapes, types) raise
:class:`DifffunInputError` directly; value checks go through :func:`check`, which
raises :class:`DifffunInputError` when the value is concrete and inserts an
``equinox.error_if`` when it is traced (under ``jit``/``vmap``/``grad``), so the same
message reaches the user either way.
"""

from __future__ import annotations

import equinox as eqx
import jax
import numpy as np


class DifffunError(Exception):
    """Base class of every error difffun raises on purpose."""


class DifffunInputError(DifffunError, ValueError):
    """Bad input: a parameter, a scenario file, a log or a CLI argument.

    The message names the field, its unit and what to do about it.
    """


class SimulationError(DifffunError, RuntimeError):
    """The ODE solver did not reach the end of the run."""


class DifffunWarning(UserWarning):
    """Base class of every warning difffun gives on purpose: a result that was
    computed but must be read with care."""


class LawNotFollowedWarning(DifffunWarning):
    """A tension-only planner run where the law needs the wire to push: the car
    does not follow the law there (``Solution.law_followed`` is False)."""


class NonFiniteGradientWarning(DifffunWarning):
    """A tuning step met a NaN or infinite gradient and was skipped (counted in the
    result's ``skipped_steps``)."""


def _is_concrete(x) -> bool:
    try:
        leaves = jax.tree_util.tree_leaves(x)
        return not any(isinstance(leaf, jax.core.Tracer) for leaf in leaves)
    except Exception:  # pragma: no cover - defensive
        return False


def check(x, bad, msg: str):
    """Return ``x``, raising ``msg`` if ``bad`` holds anywhere.

    Eagerly (``bad`` concrete) this raises :class:`DifffunInputError`. Under a JAX
    transformation it becomes ``eqx.error_if``: use the returned value, or the check
    is removed as dead code.
    """
    if _is_concrete(bad):
        # numpy, not jnp: under an outer jit, jnp would stage the reduction of a
        # concrete value into the trace and it could not be read as a bool.
        if bool(np.any(np.asarray(bad))):
            raise DifffunInputError(msg)
        return x
    return eqx.error_if(x, bad, msg)


def one_line(exc: BaseException) -> str:
    """The first meaningful line of an exception message, for the CLI."""
    text = str(exc)
    # equinox runtime errors carry their message after a banner; find our line.
    for marker in ("EquinoxRuntimeError: ", "_EquinoxRuntimeError: "):
        if marker in text:
            text = text.split(marker, 1)[1]
            break
    for line in text.splitlines():
        line = line.strip()
        if line and set(line) != {"-"} and not line.startswith("Above is"):
            return line
    return type(exc).__name__
