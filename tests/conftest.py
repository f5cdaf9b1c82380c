import os

# The CLI turns on JAX's persistent compilation cache; tests that call it in-process
# must not switch the whole test process to a disk cache (test_outputs.py checks the
# cache itself, in a subprocess).
os.environ["DIFFFUN_NO_CACHE"] = "1"

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import difffun  # noqa: E402,F401  (also enables float64)


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: long-running; excluded from the default run")


#: The longest files (seconds of one worker, measured 2026-12-16) run first: with
#: ``--dist loadfile`` the workers take whole files in collection order, so a long
#: file collected last (alphabetically, test_tune.py) ran alone at the end of the run.
_LONGEST_FIRST = (
    "test_tune.py",  # ~140 s
    "test_drive.py",  # ~110 s
    "test_stick_slip.py",  # ~105 s
    "test_identify.py",  # ~75 s
    "test_batch_sweep.py",  # ~70 s
    "test_tune_slp.py",  # ~55 s
    "test_physics.py",  # ~55 s
    "test_transforms.py",  # ~50 s
    "test_crane.py",  # ~50 s
    "test_errors.py",  # ~45 s
)


def pytest_collection_modifyitems(config, items):
    """Put the longest files first (a stable sort: the order within a file and of
    the other files is kept)."""
    rank = {name: i for i, name in enumerate(_LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))
