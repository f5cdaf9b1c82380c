"""difffun: differentiable simulation of cable-hauled transport in JAX.

Importing difffun turns on JAX's float64 mode (``jax_enable_x64``): E·A is about 1e8 N
and positions matter to the millimetre, so single precision is not enough.
"""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

from ._errors import DifffunError as DifffunError  # noqa: E402
from ._errors import DifffunInputError as DifffunInputError  # noqa: E402
from ._errors import SimulationError as SimulationError  # noqa: E402
from ._solve import SolverOptions as SolverOptions  # noqa: E402
