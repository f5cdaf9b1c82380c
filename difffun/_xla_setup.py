"""The one XLA:CPU option difffun sets: run a solver's step loop as one function.

XLA:CPU executes a compiled program as a sequence of *thunks*, one per fused kernel,
each dispatched at run time. A funicular's state is four to seven float64 numbers, so a
solver step is some hundred tiny kernels and their dispatch, not their arithmetic, is
most of its cost. XLA:CPU has a pass for exactly this case (``SmallWhileLoopHoisting``):
a ``while`` loop whose one iteration reads and writes fewer bytes than a threshold is
compiled into a single function that runs the whole loop, with no dispatch between
kernels. XLA's default threshold is 1024 bytes, below a single run's solver loop.

At import, difffun raises it to :data:`SMALL_LOOP_BYTES` by adding
``--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=...`` to the
``XLA_FLAGS`` environment variable. This changes how loops are compiled, not what they
compute (the same operations, with the same float64 functions); results agree with
XLA's default to the solver's tolerance, not bit for bit (``tests/test_xla_setup.py``
compares a run of each). On ``experiments/bench_simulate.py``'s workloads a single
forward run, the planner and the gradients got about 3x faster (see the README's
Performance section for the measured figures, and ``experiments/bench_xla_setup.py``
for the option's effect on each kind of program, measured with and without it in
alternated processes). The threshold is chosen so that the sweep engine's chunks of
1024 points keep XLA's default code (their loop bodies touch more than 100 kB); the
SLP's batched Jacobians keep 4 of their 7 loops and run as fast as before
(``bench_xla_setup.py``: within the noise, values to the bit). A batched loop of
moderate size compiled as one function can run slower than XLA's default (the 10 MB
trial below); ``DIFFFUN_XLA_SETUP=0`` is there for such workloads.

Only the CPU compiler reads this option; keys starting with ``xla_`` are not passed to
LLVM, so the GPU backend ignores it. ``XLA_FLAGS`` is inherited by child processes, so
a child that imports difffun finds the option there and reports it as applied. It is
left alone, and reported by :func:`xla_setup`, when

* ``DIFFFUN_XLA_SETUP=0`` (or ``false``, ``off``, ``no``) is set in the environment:
  opt out (an option inherited from a parent is then removed; ``1``, ``true``,
  ``on``, ``yes`` or unset keep the option, and any other value warns and is taken
  as unset);
* ``XLA_FLAGS`` already sets ``xla_backend_extra_options`` (the user's own choice), or
  is a flag file (XLA reads it as a file name unless it starts with ``-``), or holds a
  token that does not start with ``-`` (where XLA stops parsing);
* JAX's backends were started before ``import difffun`` (XLA reads ``XLA_FLAGS``
  once, when the first backend starts): then the option cannot take effect, and on a
  CPU backend difffun warns once (:class:`~difffun.DifffunWarning`) and says how to
  fix it.
"""

from __future__ import annotations

import os
import warnings
from typing import NamedTuple

__all__ = ["SMALL_LOOP_BYTES", "XlaSetup", "xla_setup", "configure", "strip_from"]

#: Loops touching fewer bytes per iteration than this are compiled as one function.
#: 100 kB: above a single run's solver loop and its forward- and reverse-mode
#: gradients over 18 parameters (experiments/bench_xla_setup.py records, for each of
#: its programs, the loops left to run kernel by kernel); below the sweep engine's
#: chunk of 1024 points (measured 2026-12-24: that chunk's compiled program is
#: identical with and without the option at 100 kB, and is hoisted at 1 MB; hoisted,
#: at 10 MB, its sweeps with all 13 metrics got slower, 24,022 and 24,878 -> 18,996
#: and 16,833 sims/s in alternated trial runs of bench_batch.py's metric_costs, 2
#: devices).
SMALL_LOOP_BYTES = 100_000

_KEY = "xla_cpu_small_while_loop_byte_threshold"
_FLAG = f"--xla_backend_extra_options={_KEY}={SMALL_LOOP_BYTES}"
_OPT_OUT = "DIFFFUN_XLA_SETUP"


class XlaSetup(NamedTuple):
    """What difffun did to XLA's options at import (:func:`xla_setup`).

    Attributes:
        status: ``"applied"`` (the option is in ``XLA_FLAGS``: difffun added it, or
            the process inherited it from a parent that imported difffun);
            ``"user"`` (``XLA_FLAGS`` already set ``xla_backend_extra_options``, or
            is a flag file or holds a token XLA would stop at: left as is);
            ``"opted_out"`` (``DIFFFUN_XLA_SETUP=0``; an inherited option of
            difffun's is removed); ``"too_late"`` (JAX's backends had started before
            ``import difffun``: the option could not take effect and was not set);
            ``"removed"`` (it was applied, but ``XLA_FLAGS`` no longer holds it: it
            was changed after ``import difffun``, and whether XLA saw the option
            depends on whether a backend had started by then).
        small_loop_bytes: the threshold in effect by difffun's doing, or ``None``.
        xla_flags: ``XLA_FLAGS`` after difffun's import.
    """

    status: str
    small_loop_bytes: int | None
    xla_flags: str

    def as_dict(self) -> dict:
        return self._asdict()


_SETUP: XlaSetup | None = None


def _backends_started() -> bool:
    try:
        from jax._src import xla_bridge
    except ImportError:  # pragma: no cover - a JAX without this module
        return False
    started = getattr(xla_bridge, "backends_are_initialized", None)
    if callable(started):
        return bool(started())
    return bool(getattr(xla_bridge, "_backends", {}))  # pragma: no cover - older JAX


_OFF = ("0", "false", "off", "no")
_ON = ("", "1", "true", "on", "yes")


def _setting() -> str:
    """``DIFFFUN_XLA_SETUP`` as compared: stripped, lower case ("" when unset)."""
    return os.environ.get(_OPT_OUT, "").strip().lower()


def _opted_out() -> bool:
    return _setting() in _OFF


def _warn_unrecognised() -> None:
    """A ``DIFFFUN_XLA_SETUP`` value that is neither an opt-out nor an opt-in (a typo
    such as ``fasle``) is taken as unset, and said so, not silently."""
    if _setting() in _OFF + _ON:
        return
    value = os.environ[_OPT_OUT]
    from ._errors import DifffunWarning

    warnings.warn(
        f"{_OPT_OUT}={value!r} is not recognised and is treated as unset: "
        f"{_OPT_OUT}=0 (or false, off, no) opts out of difffun's XLA option, 1 (or "
        "true, on, yes) or unset keeps it",
        DifffunWarning,
        stacklevel=4,  # the user's `import difffun` (past the import machinery)
    )


def _users_own(flags: str) -> bool:
    """``XLA_FLAGS`` that difffun must not touch: a flag file (XLA reads the variable
    as a file name unless it starts with ``-``), a token XLA would stop parsing at
    (one not starting with ``-``), or the user's own backend options."""
    tokens = flags.split()
    if any(not t.startswith("-") for t in tokens):
        return True
    return any(t.startswith("--xla_backend_extra_options") for t in tokens
               if t != _FLAG)


def configure() -> XlaSetup:
    """Set the option if it can still take effect (called once, by ``import difffun``);
    return what was done. Later calls return the first call's record."""
    global _SETUP
    if _SETUP is not None:
        return _SETUP
    flags = os.environ.get("XLA_FLAGS", "")
    inherited = _FLAG in flags.split()
    _warn_unrecognised()
    if _opted_out():
        if inherited and not _backends_started():
            flags = _without_flag(flags)
            os.environ["XLA_FLAGS"] = flags
        _SETUP = XlaSetup("opted_out", None, flags)
    elif _users_own(flags):
        _SETUP = XlaSetup("user", None, flags)
    elif inherited:
        _SETUP = XlaSetup("applied", SMALL_LOOP_BYTES, flags)
    elif _backends_started():
        _SETUP = XlaSetup("too_late", None, flags)
        _warn_too_late()
    else:
        flags = f"{flags} {_FLAG}".strip()
        os.environ["XLA_FLAGS"] = flags
        _SETUP = XlaSetup("applied", SMALL_LOOP_BYTES, flags)
    return _SETUP


def _warn_too_late() -> None:
    import jax

    from ._errors import DifffunWarning

    if jax.default_backend() != "cpu":
        return
    warnings.warn(
        "JAX's CPU backend started before `import difffun`, so difffun could not set "
        f"XLA:CPU's small-loop option ({_KEY}); single simulations and their "
        "gradients run about 3x slower. Import difffun before running any JAX "
        f"computation, or add {_FLAG} to XLA_FLAGS before Python starts; "
        f"{_OPT_OUT}=0 silences this",
        DifffunWarning,
        stacklevel=4,  # the user's `import difffun` (past the import machinery)
    )


def xla_setup() -> XlaSetup:
    """What ``import difffun`` did to XLA's options: an :class:`XlaSetup` (see this
    module's documentation, and the README's Performance section). ``"removed"`` if
    the option was applied but ``XLA_FLAGS`` no longer holds it."""
    setup = configure()
    now = os.environ.get("XLA_FLAGS", "").split()
    if setup.status == "applied" and _FLAG not in now:
        return setup._replace(status="removed", small_loop_bytes=None)
    return setup


def strip_from(env: dict) -> dict:
    """``env`` (a copy, for a child process) without difffun's option in its
    ``XLA_FLAGS``: so that a child importing another version of difffun, or none,
    compiles with XLA's default unless it sets the option itself (the A/B benchmarks
    of two source trees)."""
    env = dict(env)
    flags = _without_flag(env.get("XLA_FLAGS", ""))
    if flags:
        env["XLA_FLAGS"] = flags
    else:
        env.pop("XLA_FLAGS", None)
    return env


def _without_flag(flags: str) -> str:
    """``XLA_FLAGS`` without difffun's option (the other flags kept, in order)."""
    return " ".join(t for t in flags.split() if t != _FLAG)
