"""difffun: differentiable simulation of cable-hauled transport in JAX.

Importing difffun turns on JAX's float64 mode (``jax_enable_x64``): E·A is about 1e8 N
and positions matter to the millimetre, so single precision is not enough. If you need
float32 elsewhere in the same process, set it back explicitly after importing.

Importing difffun also raises one XLA:CPU compiler threshold in ``XLA_FLAGS``, so that a
solver's step loop compiles into a single function (about 3x faster single runs and
gradients on CPU). It must happen before JAX starts a backend, so import difffun before
running any JAX computation. ``difffun.xla_setup()`` reports what was done;
``DIFFFUN_XLA_SETUP=0`` opts out (see ``difffun/_xla_setup.py``).
"""

import jax as _jax

from ._xla_setup import configure as _configure_xla

_configure_xla()  # before anything can start a JAX backend: see _xla_setup.py
_jax.config.update("jax_enable_x64", True)

from . import _objectives as objectives  # noqa: E402,F401  (df.objectives)
from . import export as export  # noqa: E402  (df.export: set points, CasADi)
from ._plant import model as model  # noqa: E402  (df.model)
from ._batch.batch import fixed_step_deviation as fixed_step_deviation  # noqa: E402
from ._batch.dispatch import clear_caches as clear_caches  # noqa: E402
from ._batch.plan import DISPATCHES as SWEEP_DISPATCHES  # noqa: E402,F401
from ._batch.batch import sweep as sweep  # noqa: E402
from ._batch.points import Grid as Grid  # noqa: E402
from ._batch.points import grid as grid  # noqa: E402
from ._batch.table import SweepTable as SweepTable  # noqa: E402
from ._batch.table import compare_tables as compare_tables  # noqa: E402
from ._drive import DriveRun as DriveRun  # noqa: E402
from ._drive import run_drive as run_drive  # noqa: E402
from ._engine.audit import Audit as Audit  # noqa: E402
from ._engine.audit import audit as audit  # noqa: E402
from ._engine.closed_loop import AbstractController as AbstractController  # noqa: E402
from ._engine.closed_loop import ClosedLoop as ClosedLoop  # noqa: E402
from ._engine.closed_loop import EnergyShapingStop as EnergyShapingStop  # noqa: E402
from ._engine.closed_loop import SpeedPI as SpeedPI  # noqa: E402
from ._engine.drives import AbstractDrive as AbstractDrive  # noqa: E402
from ._engine.drives import CapstanKinematics as CapstanKinematics  # noqa: E402
from ._engine.drives import CapstanState as CapstanState  # noqa: E402
from ._engine.drives import MotorTorque as MotorTorque  # noqa: E402
from ._engine.drives import Planner as Planner  # noqa: E402
from ._engine.friction import FrictionEvents as FrictionEvents  # noqa: E402
from ._engine.simulate import check_scenario as check_scenario  # noqa: E402
from ._engine.simulate import plan as plan  # noqa: E402
from ._engine.simulate import simulate as simulate  # noqa: E402
from ._engine.slack import SlackIntervals as SlackIntervals  # noqa: E402
from ._engine.solution import COLUMN_UNITS as COLUMN_UNITS  # noqa: E402
from ._engine.solution import COLUMNS as COLUMNS  # noqa: E402
from ._engine.solution import Solution as Solution  # noqa: E402
from ._engine.solve import SolverOptions as SolverOptions  # noqa: E402
from ._errors import RESULTS as RESULTS  # noqa: E402
from ._errors import DifffunError as DifffunError  # noqa: E402
from ._errors import DifffunInputError as DifffunInputError  # noqa: E402
from ._errors import DifffunWarning as DifffunWarning  # noqa: E402
from ._xla_setup import XlaSetup as XlaSetup  # noqa: E402
from ._xla_setup import xla_setup as xla_setup  # noqa: E402
from ._errors import LawNotFollowedWarning as LawNotFollowedWarning  # noqa: E402
from ._errors import NonFiniteGradientWarning as NonFiniteGradientWarning  # noqa: E402
from ._errors import SimulationError as SimulationError  # noqa: E402
from ._export import render_setpoints as render_setpoints  # noqa: E402
from ._export import setpoint_table as setpoint_table  # noqa: E402
from ._identify.identify import IdentifiabilityWarning as IdentifiabilityWarning  # noqa: E402
from ._identify.identify import IdentificationResult as IdentificationResult  # noqa: E402
from ._identify.identify import identify as identify  # noqa: E402
from ._identify.logs import Log as Log  # noqa: E402
from ._identify.logs import SmoothingSplineLaw as SmoothingSplineLaw  # noqa: E402
from ._identify.logs import read_log as read_log  # noqa: E402
from ._identify.logs import synthetic_log as synthetic_log  # noqa: E402
from ._io import write_json as write_json  # noqa: E402
from ._laws import AbstractMotionLaw as AbstractMotionLaw  # noqa: E402
from ._laws import ConstantDeceleration as ConstantDeceleration  # noqa: E402
from ._laws import Cycloidal as Cycloidal  # noqa: E402
from ._laws import FourierDeceleration as FourierDeceleration  # noqa: E402
from ._laws import FreeFormDeceleration as FreeFormDeceleration  # noqa: E402
from ._laws import FreeFormStop as FreeFormStop  # noqa: E402
from ._laws import InputShaped as InputShaped  # noqa: E402
from ._laws import Kinematics as Kinematics  # noqa: E402
from ._laws import Polynomial345 as Polynomial345  # noqa: E402
from ._laws import Polynomial4567 as Polynomial4567  # noqa: E402
from ._laws import SCurve as SCurve  # noqa: E402
from ._laws import TabulatedLaw as TabulatedLaw  # noqa: E402
from ._objectives import METRIC_NAMES as METRIC_NAMES  # noqa: E402
from ._objectives import METRIC_UNITS as METRIC_UNITS  # noqa: E402
from ._objectives import metrics as metrics  # noqa: E402
from ._objectives import power_balance as power_balance  # noqa: E402
from ._plant import model  # noqa: E402
from ._plant.drivetrain import Gearbox as Gearbox  # noqa: E402
from ._plant.drivetrain import GearMesh as GearMesh  # noqa: E402
from ._plant.drivetrain import MotorLimits as MotorLimits  # noqa: E402
from ._plant.drivetrain import mesh_forces as mesh_forces  # noqa: E402
from ._plant.model import Statics as Statics  # noqa: E402
from ._plant.model import initial_statics as initial_statics  # noqa: E402
from ._plant.params import CASES as CASES  # noqa: E402
from ._plant.params import PARAM_UNITS as PARAM_UNITS  # noqa: E402
from ._plant.params import FunicularParams as FunicularParams  # noqa: E402
from ._plant.params import batch_axes as batch_axes  # noqa: E402
from ._plant.params import paper as paper  # noqa: E402
from ._plant.params import paper_case as paper_case  # noqa: E402
from ._plant.track import TrackProfile as TrackProfile  # noqa: E402
from ._scenario import LAW_KINDS as LAW_KINDS  # noqa: E402
from ._scenario import DriveSetup as DriveSetup  # noqa: E402
from ._scenario import Scenario as Scenario  # noqa: E402
from ._scenario import law_from_table as law_from_table  # noqa: E402
from ._scenario import law_to_table as law_to_table  # noqa: E402
from ._scenario import law_to_toml as law_to_toml  # noqa: E402
from ._scenario import load_scenario as load_scenario  # noqa: E402
from ._scenario import paper_scenario as paper_scenario  # noqa: E402
from ._scenario import parse_drive_tables as parse_drive_tables  # noqa: E402
from ._scenario import parse_scenario as parse_scenario  # noqa: E402
from ._tune.gains import tune_gains as tune_gains  # noqa: E402
from ._tune.polish import PolishResult as PolishResult  # noqa: E402
from ._tune.polish import lowest_peak as lowest_peak  # noqa: E402
from ._tune.polish import polish_min_peak as polish_min_peak  # noqa: E402
from ._tune.polish import shortest_stop as shortest_stop  # noqa: E402
from ._tune.polish import stop_settings as stop_settings  # noqa: E402
from ._tune.polish import tail_shape as tail_shape  # noqa: E402
from ._tune.stop import StopTuning as StopTuning  # noqa: E402
from ._tune.stop import tune_stop as tune_stop  # noqa: E402
from ._tune.tune import Constraint as Constraint  # noqa: E402
from ._tune.tune import TuneProblem as TuneProblem  # noqa: E402
from ._tune.tune import TuneResult as TuneResult  # noqa: E402
from ._tune.tune import TuningObjective as TuningObjective  # noqa: E402
from ._tune.tune import design_free_form_stop as design_free_form_stop  # noqa: E402
from ._tune.tune import designed_stop_shape as designed_stop_shape  # noqa: E402
from ._tune.tune import fit_free_form_stop as fit_free_form_stop  # noqa: E402
from ._tune.tune import min_peak_acceleration_problem as min_peak_acceleration_problem  # noqa: E402
from ._tune.tune import run_batch as run_batch  # noqa: E402
from ._tune.tune import shortest_stop_problem as shortest_stop_problem  # noqa: E402
from ._tune.tune import stack_scenarios as stack_scenarios  # noqa: E402
from ._tune.tune import tune as tune  # noqa: E402
from ._tune.tune import tuning_objective as tuning_objective  # noqa: E402
from ._version import __version__ as __version__  # noqa: E402
