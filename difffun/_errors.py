"""Errors raised by difffun, the one type of failure, and a check that works eagerly
and under jit.

Two tiers, as in equinox: facts known before tracing (names, shapes, types) raise
:class:`DifffunInputError` directly; value checks go through :func:`check`, which
raises :class:`DifffunInputError` when the value is concrete and inserts an
``equinox.error_if`` when it is traced (under ``jit``/``vmap``/``grad``), so the same
message reaches the user either way.

Every way a run can fail is a member of :class:`RESULTS` (diffrax's solver results
and the scenario checks): ``Solution.result``, a sweep's ``status`` column and the
messages of :class:`SimulationError` and of the scenario checks come from it.
"""

from __future__ import annotations

import contextlib
import difflib

import diffrax
import equinox as eqx
import jax
import numpy as np
from equinox import _errors as _eqx_errors  # see checks_already_made


class DifffunError(Exception):
    """Base class of every error difffun raises on purpose.

    Attributes:
        result: the :class:`RESULTS` member the error reports, where there is one (a
            scenario check, a solver failure); else ``None``.
    """

    result = None


class DifffunInputError(DifffunError, ValueError):
    """Bad input: a parameter, a scenario file, a log or a CLI argument.

    The message names the field, its unit and what to do about it.
    """


class SimulationError(DifffunError, RuntimeError):
    """The ODE solver did not reach the end of the run."""


class RESULTS(diffrax.RESULTS):  # pyright: ignore[reportGeneralTypeIssues]
    """Why a run failed, or ``RESULTS.successful``: one equinox enumeration.

    Every member of ``diffrax.RESULTS`` (the solver's outcomes: ``successful``,
    ``max_steps_reached``, ``dt_min_reached``, ``nonfinite``, ...), plus one member per
    scenario check (:func:`~difffun.check_scenario`), whose message is the check's:

    - ``initial_speed_nonfinite``: the initial speed (m/s) is NaN or infinite;
    - ``slack_wire_1``, ``slack_wire_2``: a wire is slack at t = 0 (tension <= 0 N);
    - ``law_end_time``: the motion law ends at a negative or infinite time (s);
    - ``wire_1_too_short``, ``wire_2_too_short``: a wire (m) is shorter than the
      travel of its car towards the capstan;

    and ``friction_events_exhausted``: a ``friction_model = "stick_slip"`` run met
    more stick/slip transitions than ``SolverOptions.max_friction_events``.

    ``Solution.result`` is a member (batched under ``vmap``); compare with ``==``
    (``sol.result == df.RESULTS.successful``), read the message with
    ``df.RESULTS[item]``, and turn a ``diffrax.RESULTS`` into a member with
    ``df.RESULTS.promote``. A sweep's ``status`` column names the member: ``"ok"``,
    the solver's name (``"max_steps_reached"``, ``"dt_min_reached"``,
    ``"nonfinite"``) or ``"invalid:<check>"``.
    """

    initial_speed_nonfinite = "initial speed is NaN or infinite; give a value in m/s"
    slack_wire_1 = (
        "wire 1 is slack at t = 0 (T1(0) <= 0 N): the initial steady state needs a "
        "pulling wire; check slope_angle (rad), the masses (kg) and the initial speed"
    )
    slack_wire_2 = (
        "wire 2 is slack at t = 0 (T2(0) <= 0 N): car 2's weight along the slope does "
        "not exceed its friction and damping; increase slope_angle (rad) or car 2's "
        "mass (kg), lower rolling_friction or car_damping (N s/m), or the speed (m/s)"
    )
    law_end_time = (
        "the motion law ends at a negative or infinite time: check its parameters "
        "(deceleration must be > 0 m/s^2, duration > 0 s)"
    )
    wire_1_too_short = (
        "wire_length_1 (m) is shorter than the travel of car 1 towards the capstan: "
        "the car would reach the top station. Use a longer wire_length_1, or a shorter "
        "stop"
    )
    wire_2_too_short = (
        "wire_length_2 (m) is shorter than the travel of car 2 towards the capstan: "
        "the car would reach the top station. Use a longer wire_length_2, or a shorter "
        "stop"
    )
    friction_events_exhausted = (
        "the stick-slip friction changed phase more often than "
        "SolverOptions(max_friction_events=...) allows before the end of the run: "
        "raise max_friction_events, or shorten the run (duration, s)"
    )


#: The members of :class:`RESULTS` that the scenario checks report, in check order.
SCENARIO_CHECKS: tuple[str, ...] = (
    "initial_speed_nonfinite",
    "slack_wire_1",
    "slack_wire_2",
    "law_end_time",
    "wire_1_too_short",
    "wire_2_too_short",
)


def as_results(result) -> RESULTS:
    """``result`` as a :class:`RESULTS` member (promoted from ``diffrax.RESULTS``)."""
    if isinstance(result, RESULTS):
        return result
    return RESULTS.promote(result)


class DifffunWarning(UserWarning):
    """Base class of every warning difffun gives on purpose: a result that was
    computed but must be read with care."""


class LawNotFollowedWarning(DifffunWarning):
    """A tension-only planner run where the law needs the wire to push: the car
    does not follow the law there (``Solution.law_followed`` is False)."""


class NonFiniteGradientWarning(DifffunWarning):
    """A tuning step met a NaN or infinite gradient. ``tune`` and the crane's tuning
    skip it (counted in the result's ``skipped_steps``); ``tune_gains`` stops there and
    returns the best gains so far."""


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


def check_result(x, bad, result: RESULTS):
    """:func:`check` with the message of a :class:`RESULTS` member.

    Eagerly the :class:`DifffunInputError` carries the member as ``.result``; under a
    JAX transformation it is the member's ``error_if`` (the same message).
    """
    if _is_concrete(bad):
        if bool(np.any(np.asarray(bad))):
            err = DifffunInputError(RESULTS[result])
            err.result = result
            raise err
        return x
    return result.error_if(x, bad)


# The banner equinox puts before the message of an ``error_if`` raised under jit.
_EQX_MARKERS = ("EquinoxRuntimeError: ", "_EquinoxRuntimeError: ")


@contextlib.contextmanager
def checks_already_made():
    """While tracing a program whose every runtime check was already made eagerly:
    the ``equinox.error_if`` checks traced into it substitute NaN instead of calling
    back to Python to raise.

    Why: an eager :func:`~difffun.simulate` checks its scenario first (in its own
    program), so the run's program repeats checks that are known to pass, and diffrax
    checks the save grids, which the run builds sorted and inside ``[0, duration]``.
    Those checks are host callbacks, and JAX neither keeps a program with a host
    callback in its persistent compilation cache nor serialises it: one callback
    makes every process recompile the run. Without them the program is the same
    arithmetic (a check that cannot fail selects ``x``).

    Equinox reads its ``EQX_ON_ERROR`` setting from a module global at trace time,
    inside its jitted ``branched_error_if_impl_jit``, whose trace cache does not key on
    it: a check traced before (with its callback) would be handed back inside the
    block, and a check traced inside the block (without) would be handed to a later
    trace outside it, silently dropping its runtime error. So the block sets that
    global *and* routes equinox's checks through a second jitted copy of the same
    function, with a trace cache of its own, and restores both after. (diffrax's
    jitted ``diffeqsolve`` keys its cache on the vector field, a fresh closure per
    run, so its traces inside and outside the block never meet;
    ``tests/test_programs.py`` traces both orders and would see them meet.) If a later
    equinox moves either name, the block changes nothing (the programs keep their
    callbacks and are recompiled per process), and that test fails.
    """
    global _CHECKED_ERROR_IF
    if not (hasattr(_eqx_errors, "EQX_ON_ERROR")
            and hasattr(_eqx_errors, "branched_error_if_impl_jit")
            and hasattr(_eqx_errors, "branched_error_if_impl")):  # pragma: no cover
        yield  # equinox moved them: nothing is changed
        return
    if _CHECKED_ERROR_IF is None:
        # A function of its own: equinox caches one jitted function per wrapped
        # function, so jitting the same branched_error_if_impl would share its cache.
        def checked_impl(*args, **kwargs):
            return _eqx_errors.branched_error_if_impl(*args, **kwargs)

        _CHECKED_ERROR_IF = eqx.filter_jit(checked_impl)
    before = (_eqx_errors.EQX_ON_ERROR, _eqx_errors.branched_error_if_impl_jit)
    _eqx_errors.EQX_ON_ERROR = "nan"
    _eqx_errors.branched_error_if_impl_jit = _CHECKED_ERROR_IF
    try:
        yield
    finally:
        _eqx_errors.EQX_ON_ERROR, _eqx_errors.branched_error_if_impl_jit = before


#: equinox's jitted check body used inside :func:`checks_already_made` (its own
#: trace cache; made at first use).
_CHECKED_ERROR_IF = None


def is_check_failure(exc: BaseException) -> bool:
    """Whether ``exc`` is a check of :func:`check` / :func:`check_result` that failed
    under a JAX transformation (an equinox runtime error), i.e. bad input, not a bug."""
    if "EquinoxRuntimeError" in type(exc).__name__:
        return True
    return isinstance(exc, RuntimeError) and any(m in str(exc) for m in _EQX_MARKERS)


def one_line(exc: BaseException) -> str:
    """The first meaningful line of an exception message, for the CLI."""
    text = str(exc)
    # equinox runtime errors carry their message after a banner; find our line.
    for marker in _EQX_MARKERS:
        if marker in text:
            text = text.split(marker, 1)[1]
            break
    for line in text.splitlines():
        line = line.strip()
        if line and set(line) != {"-"} and not line.startswith("Above is"):
            return line
    return type(exc).__name__


def did_you_mean(name, known, template: str = "; did you mean {!r}?") -> str:
    """The hint for an unknown name: ``template`` filled with the closest of
    ``known`` to ``name``, or ``""`` when nothing is close. The one place the
    "did you mean" of every unknown name (parameter, metric, column, table key, law
    kind, sweep axis) comes from."""
    close = difflib.get_close_matches(str(name), [str(k) for k in known], n=1)
    return template.format(close[0]) if close else ""
