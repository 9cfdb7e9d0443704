"""Pre-registration 29's record check: for each run directory given, the ways home of its teacher
whose chained polish rounds came back to an abstract state, and the ways a loop cut gives
(`loop_cuts`; the node at each place is the one most of the plan's chained states there are in,
`plan_pools`, as these run directories were made before `plan_nodes` existed).

Usage: python docs/runs/pre29/loops.py RUN_DIR... (the teacher is checkpoints/teacher.pt, or for a
state run checkpoints/last.pt); prints per run the number of ways home and those with a loop: its
length, its latest chained rounds, the plan, and each cut way.
"""

from __future__ import annotations

import sys
from pathlib import Path

from flatland_tools import runs
from flatland_tools.agents.hierarchy.checkpoint import load_trainer
from flatland_tools.agents.hierarchy.plan_places import majority_node
from flatland_tools.agents.manager.planning import loop_cuts
from flatland_tools.spec import resolve_scene
from flatland_tools.world import World

for run_dir in map(Path, sys.argv[1:]):
    name = "teacher.pt" if (run_dir / "checkpoints" / "teacher.pt").is_file() else "last.pt"
    try:
        teacher = load_trainer(runs.load_checkpoint(run_dir, f"checkpoints/{name}"))
        if teacher.config.inputs != "state":
            raise ValueError(f"{name} is a pixel run's")
    except Exception as error:  # a run of older code, or no teacher
        print(f"{run_dir}: not read ({str(error)[:60]})")
        continue
    teacher.plan_nodes = {}
    ways = teacher.ways_home()  # without cuts: no node is known along the plans
    world = World(resolve_scene(teacher.config.scene), teacher.config.backend)
    pools = teacher.plan_pools.items()
    teacher.plan_nodes = {prefix: majority_node(world, states) for prefix, states in pools if states}
    world.close()
    looped = [(way, loop_cuts(way, teacher.place_nodes(way))) for way in ways]
    looped = [(way, cuts) for way, cuts in looped if cuts]
    follows = len(teacher.sequence())
    print(f"{run_dir}: {len(ways)} ways home, {len(looped)} with a loop; follows {follows} macro-steps")
    for way, cuts in looped:
        rounds = [round(x, 2) for x in teacher.plan_tallies.get(way, [])[-6:]]
        print(f"    {len(way)} steps, chained {rounds}: {' | '.join(way)}")
        for cut in cuts:
            found = ", a way already found" if cut in ways else ""
            print(f"      cut ({len(cut)}{found}): {' | '.join(cut)}")
