"""Command-line entry points: ``flatland-train``, ``flatland-eval``, ``flatland-play``, ``flatland-sweep``.

``flatland-train`` starts a run (``--out``), continues one (``--resume``), starts one from another
run's checkpoint (``--init-from RUN_DIR``: fine-tuning, e.g. on another ``--backend``) or trains the
flat PPO baseline (``--baseline flat``). Bad input (a missing or corrupt run, flags that contradict
the checkpoint) stops with a message naming both values and exit code 2, with nothing written.
``flatland-eval`` lives in `flatland_tools.report.evaluate_cli`; ``flatland-sweep`` (seeds x settings
as Ray Tune trials) in `sweep` and `flatland_tools.sweep`.

Modules: `common` (flag choices, errors, config), `train_args` (the parser), `run_sources`
(new, resumed, fine-tuned, distilled and flat runs), `train` (the loop and what it writes), `play`.
"""

from __future__ import annotations

import os

USER_SDL_VIDEODRIVER = os.environ.get("SDL_VIDEODRIVER")
"""The user's own SDL video driver (None: unset) before the offscreen default below; flatland-play
--render human restores it."""
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

from flatland_tools.cli.play import eval_main, play_main  # noqa: E402 (after the SDL defaults)
from flatland_tools.cli.sweep import sweep_main  # noqa: E402
from flatland_tools.cli.train import train_main  # noqa: E402

__all__ = ["eval_main", "play_main", "sweep_main", "train_main"]
