"""`PybulletOptions`: numerics and physical tuning of the PyBullet backend (`backend`)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PybulletOptions"]


@dataclass(frozen=True)
class PybulletOptions:
    """Numerics and physical tuning of the 3D engine (units: seconds, newtons, metres)."""

    substeps: int = 24
    """Physics steps per control step (time step = control_dt / substeps)."""
    iterations: int = 10
    """Solver iterations per physics step."""
    inner_iterations: int = 10
    """Bullet's ``numNonContactInnerIterations``: extra passes over joints and welds per iteration."""
    joint_erp: float = 0.8
    """Error reduction per physics step of welds and joint limits, in (0, 1]: Bullet's default 0.2 lets a
    loaded weld yield ~5 mm / 25 mrad (e.g. a T pressed against the target by 50 N m motors)."""
    gui: bool = False
    """Open Bullet's GUI window (only when a display exists; otherwise DIRECT with a warning), its
    camera on the table from behind the arms (`backend.gui_camera`); ``flatland-play
    --backend pybullet --render human`` sets it."""
    motor_force_scale: float = 1.0
    """Joint motor force = this x the spec's ``max_torque``."""
    weld_max_force: float = 5000.0
    """Force limit of a magnet weld, newtons (Bullet's default is 500)."""
    tool_target_friction: float = 0.25
    """Friction coefficient between a tool and the target (the 2D backend's is 0.5 x 0.5)."""
    contact_threshold: float = 0.0
    """Free bodies' ``contactProcessingThreshold``, metres: contact points farther apart are not solved
    (Bullet's default 0.02 also solves the magnet discs' near-misses with the table)."""
    wall_friction: float = 0.1
    """Friction coefficient between a wall and a tool or link (the 2D backend's is 0.2 x 0.5)."""
    damping: float = 0.0
    """Linear and angular velocity damping of every body, 1/s."""
    arm_clearance: float = 0.01
    """Gap between the top of the tallest free body and the bottom of the arm links, metres."""
    wall_height: float = 0.0
    """Wall height, metres (0: just above the arm plane)."""
    foot_radius: float = 0.002
    """Radius of the four small spheres a free body stands on, metres (see `_free_body_parts`)."""
    tilt_inertia_scale: float = 3.0
    """Free bodies' moments of inertia about horizontal axes, as multiples of a solid box's: large
    keeps tools and target flat on the table (Bullet's box-on-plane contacts rock and creep otherwise)."""
    magnet_check_every: int = 2
    """Sample magnet positions every this many substeps (swept test in between)."""

    def validate(self) -> None:
        for name in ("substeps", "iterations", "inner_iterations", "magnet_check_every"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        for name in ("motor_force_scale", "weld_max_force", "tilt_inertia_scale"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        if not 0 < self.joint_erp <= 1:
            raise ValueError(f"joint_erp must be in (0, 1], got {self.joint_erp!r}")
        for name in (
            "tool_target_friction",
            "wall_friction",
            "damping",
            "arm_clearance",
            "wall_height",
            "contact_threshold",
            "foot_radius",
        ):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
