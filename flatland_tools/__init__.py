"""flatland_tools: agents that learn to build a tool and use it (Li & Choe), on pymunk and PyBullet.

Data flow: ``spec`` (scene data) -> ``backends`` (engines) -> ``world`` (salient points, magnet rule)
-> ``envs`` (gymnasium) -> ``agents`` (PPO workers, DDQN manager) -> ``cli`` / ``report``.
"""

from flatland_tools.registration import register_envs

__version__ = "0.1.0"

register_envs()
