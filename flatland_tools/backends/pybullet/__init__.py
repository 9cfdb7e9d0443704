"""The 3D backend on PyBullet: `backend` (`PybulletBackend`) and its parts, one module each."""
