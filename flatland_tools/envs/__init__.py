"""Gymnasium environments, registered on import:

* ``flatland_tools/ToolEnv-v0`` — the whole task with primitive control.
* ``flatland_tools/SubtaskEnv-v0`` — one macro-step, for workers.
* ``flatland_tools/ManagerEnv-v0`` — the SMDP over macro-steps, for the manager.

Every id accepts ``backend=`` (``"pymunk"`` or ``"pybullet"``) and ``scene=`` (a preset name or a
``.json``/``.toml`` scene file) keyword arguments.
"""

from flatland_tools.envs.manager_env import ManagerEnv, WorkerPolicy
from flatland_tools.envs.observation import CAMERAS, INPUT_MODES, Observer
from flatland_tools.envs.subtask_env import SubtaskEnv
from flatland_tools.envs.tool_env import ToolEnv
from flatland_tools.envs.wrappers import FrameStackImage
from flatland_tools.registration import ENV_IDS, register_envs

register_envs()

__all__ = [
    "CAMERAS",
    "ENV_IDS",
    "INPUT_MODES",
    "FrameStackImage",
    "ManagerEnv",
    "Observer",
    "SubtaskEnv",
    "ToolEnv",
    "WorkerPolicy",
]
