"""Command-line entry points: ``flatland-train``, ``flatland-eval``, ``flatland-play``.

``flatland-train`` starts a run (``--out``), continues one (``--resume``), starts one from another
run's checkpoint (``--init-from RUN_DIR``: fine-tuning, e.g. on another ``--backend``) or trains the
flat PPO baseline (``--baseline flat``). Bad input (a missing or corrupt run, flags that contradict
the checkpoint) stops with a message naming both values and exit code 2, with nothing written.
``flatland-eval`` lives in `flatland_tools.report.evaluate_cli`.

Modules: `common` (flag choices, errors, config), `train_args` (the parser), `run_sources`
(new, resumed, fine-tuned, distilled and flat runs), `train` (the loop and what it writes), `play`.
"""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

from flatland_tools.cli.play import eval_main, play_main
from flatland_tools.cli.train import train_main

__all__ = ["eval_main", "play_main", "train_main"]
