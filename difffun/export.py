"""Export difffun's laws and model to the tools around it.

* :func:`setpoint_table` / :func:`render_setpoints`: a law's capstan set points at a
  PLC cycle time, as CSV, JSON, a C header or IEC 61131-3 Structured Text (the job of
  ``difffun export``).
* :func:`casadi_dynamics`: the model's right-hand side as a ``casadi.Function`` for
  MPC and optimal control (CasADi, acados); needs the optional ``casadi`` extra.
"""

from ._casadi import CASADI_INPUTS as CASADI_INPUTS
from ._casadi import casadi_dynamics as casadi_dynamics
from ._export import SETPOINT_COLUMNS as SETPOINT_COLUMNS
from ._export import SETPOINT_FORMATS as SETPOINT_FORMATS
from ._export import render_setpoints as render_setpoints
from ._export import setpoint_table as setpoint_table

__all__ = ["CASADI_INPUTS", "SETPOINT_COLUMNS", "SETPOINT_FORMATS", "casadi_dynamics",
           "render_setpoints", "setpoint_table"]
