import jax

jax.config.update("jax_enable_x64", True)

import difffun  # noqa: E402,F401  (also enables float64)


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: long-running; excluded from the default run")
