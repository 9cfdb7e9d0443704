"""``flatland-sweep``: many ``flatland-train`` runs (seeds x settings) as Ray Tune trials.

Modules: `plan` (seeds, grid, trials, the sweep directory), `progress` (what a run directory
says about its run), `attempts` (each trial's launches and errors), `table` (``flatland-eval``
over every trial and the sweep's table) import no Ray; `trial` (the Tune trainable: one
``flatland-train`` process per trial), `live` (a line per trial while the sweep runs) and `driver`
(Ray, the Tuner, restore) do.

Layout of ``SWEEP_DIR``::

    sweep.json             the trials (names, seeds, settings, commands): a re-run must match it
    settings/<label>.json  the config fields of each setting (``flatland-train --config``)
    trials/<trial>/        each trial's run directory (the real checkpoint)
    attempts/<trial>.json  each launch of the trial's process: new or resumed, exit, error
    logs/<trial>.log       the trial's flatland-train output, every attempt
    tensorboard/<trial>    a link to trials/<trial>/tensorboard
    ray/tune/              Ray Tune's experiment state (restore)
    eval/                  flatland-eval over the finished trials
    table.md, table.json   the sweep's table
"""
