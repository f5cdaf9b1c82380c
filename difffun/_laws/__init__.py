"""Motion laws: one per file, all on :class:`AbstractMotionLaw`."""

from ._base import AbstractMotionLaw as AbstractMotionLaw
from ._base import Kinematics as Kinematics
from .constant import ConstantDeceleration as ConstantDeceleration
from .cycloidal import Cycloidal as Cycloidal
from .tabulated import TabulatedLaw as TabulatedLaw
