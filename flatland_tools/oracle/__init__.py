"""The scripted oracle: inverse-kinematics control of every macro-step, reading only the `World` API.

``kinematics`` (arm models and IK) -> ``controller`` (`Oracle`: staged plans per macro-step) ->
``plans`` (`run_macro_step`, the T plan, single-stick baselines, `OracleWorker`).
"""

from flatland_tools.oracle.controller import CLEARANCE, MARGIN, PRE_DISTANCE, PULL_STEP, Oracle, Snapshot
from flatland_tools.oracle.kinematics import ArmModel, dls_rates
from flatland_tools.oracle.plans import (
    T_SUBTASKS,
    OracleWorker,
    PlanResult,
    run_macro_step,
    run_plan,
    single_stick_plan,
    t_tool_plan,
    t_tool_subtasks,
)

__all__ = [
    "CLEARANCE",
    "MARGIN",
    "PRE_DISTANCE",
    "PULL_STEP",
    "T_SUBTASKS",
    "ArmModel",
    "Oracle",
    "OracleWorker",
    "PlanResult",
    "Snapshot",
    "dls_rates",
    "run_macro_step",
    "run_plan",
    "single_stick_plan",
    "t_tool_plan",
    "t_tool_subtasks",
]
