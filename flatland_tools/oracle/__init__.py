"""The scripted oracle: inverse-kinematics control of every macro-step, reading only the `World` API.

``kinematics`` (arm models and IK) -> ``stages`` (snapshots, goals, stages, rakes) -> ``controller``
(`Oracle`: staged plans per macro-step, with the mixins ``geometry`` (assemblies, clearance,
routes), ``join`` (bringing two tool magnets together) and ``drag`` (parking, hooks, pulls)) ->
``plans`` (`run_macro_step`, the T plan, single-stick baselines, `OracleWorker`).
"""

from flatland_tools.oracle.controller import Oracle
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
from flatland_tools.oracle.stages import CLEARANCE, MARGIN, PRE_DISTANCE, PULL_STEP, Snapshot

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
