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
