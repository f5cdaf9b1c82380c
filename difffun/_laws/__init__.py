"""Motion laws: one per file, all on :class:`AbstractMotionLaw`."""

from ._base import AbstractMotionLaw as AbstractMotionLaw
from ._base import Kinematics as Kinematics
from .constant import ConstantDeceleration as ConstantDeceleration
from .cycloidal import Cycloidal as Cycloidal
from .fourier import FourierDeceleration as FourierDeceleration
from .free_form import FreeFormDeceleration as FreeFormDeceleration
from .free_form import FreeFormStop as FreeFormStop
from .input_shaped import InputShaped as InputShaped
from .polynomial import Polynomial345 as Polynomial345
from .polynomial import Polynomial4567 as Polynomial4567
from .s_curve import SCurve as SCurve
from .tabulated import TabulatedLaw as TabulatedLaw
