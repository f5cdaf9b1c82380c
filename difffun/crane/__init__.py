"""The gantry crane and its IDA-PBC controller (crane.md).

A cart on a rail carries a payload on a cable wound on a winch drum. The rigid-cable
model is port-Hamiltonian in q = (θ, x, φ); the controller shapes the potential energy
and injects damping (Banavar, Kazi, Ortega, Manjarekar, MTNS 2006). Extensions: an
elastic cable (the funicular's wire law), smooth actuator saturation, the cable tension,
and gradient tuning of the gains over a batch of payload masses.

Quick start::

    import difffun.crane as crane

    run = crane.slide_run(2)
    sol = crane.simulate(run, crane.default_gains(run.params, run.target))
    print(crane.metrics(sol).to_dict())
"""

from ._control import annihilator as annihilator
from ._control import control as control
from ._control import damping_input as damping_input
from ._control import default_gains as default_gains
from ._control import desired_hamiltonian as desired_hamiltonian
from ._control import desired_potential as desired_potential
from ._control import energy_shaping_input as energy_shaping_input
from ._control import holding_input as holding_input
from ._control import saturate as saturate
from ._control import target_configuration as target_configuration
from ._elastic import ElasticCable as ElasticCable
from ._elastic import cable_stretch as cable_stretch
from ._elastic import elastic_cable as elastic_cable
from ._elastic import elastic_desired_energy as elastic_desired_energy
from ._elastic import elastic_dynamics as elastic_dynamics
from ._elastic import elastic_energy as elastic_energy
from ._elastic import elastic_hamiltonian as elastic_hamiltonian
from ._elastic import elastic_mass_matrix as elastic_mass_matrix
from ._elastic import elastic_velocities as elastic_velocities
from ._elastic import wire_tension as wire_tension
from ._model import INPUT_MATRIX as INPUT_MATRIX
from ._model import cable_length as cable_length
from ._model import cable_tension as cable_tension
from ._model import drum_angle as drum_angle
from ._model import hamiltonian as hamiltonian
from ._model import hamiltonian_dynamics as hamiltonian_dynamics
from ._model import mass_matrix as mass_matrix
from ._model import momenta as momenta
from ._model import payload_position as payload_position
from ._model import potential as potential
from ._model import velocities as velocities
from ._params import SLIDE_RUNS as SLIDE_RUNS
from ._params import SLIDE_TARGET as SLIDE_TARGET
from ._params import ActuatorLimits as ActuatorLimits
from ._params import CraneGains as CraneGains
from ._params import CraneParams as CraneParams
from ._params import CraneScenario as CraneScenario
from ._params import actuator_limits as actuator_limits
from ._params import crane_gains as crane_gains
from ._params import crane_params as crane_params
from ._params import crane_scenario as crane_scenario
from ._params import slide_run as slide_run
from ._plot import plot_comparison as plot_comparison
from ._plot import plot_run as plot_run
from ._simulate import rigid_initial_state as rigid_initial_state
from ._simulate import simulate as simulate
from ._solution import COLUMNS as COLUMNS
from ._solution import METRIC_UNITS as METRIC_UNITS
from ._solution import SIGNAL_UNITS as SIGNAL_UNITS
from ._solution import CraneMetrics as CraneMetrics
from ._solution import CraneSolution as CraneSolution
from ._solution import SlackCableError as SlackCableError
from ._solution import check_tension as check_tension
from ._solution import metrics as metrics
from ._solution import settling_time as settling_time
from ._tune import TRANSPORT_LIMITS as TRANSPORT_LIMITS
from ._tune import TUNING_MASSES as TUNING_MASSES
from ._tune import TuneResult as TuneResult
from ._tune import TuningWeights as TuningWeights
from ._tune import evaluate_gains as evaluate_gains
from ._tune import gains_to_raw as gains_to_raw
from ._tune import raw_to_gains as raw_to_gains
from ._tune import soft_settling_time as soft_settling_time
from ._tune import transport_task as transport_task
from ._tune import tune as tune
from ._tune import tuning_loss as tuning_loss
from ._tune import tuning_value_and_grad as tuning_value_and_grad
