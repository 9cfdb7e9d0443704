"""The hierarchy: the trainer that joins manager and workers (`trainer`, `workers`, `plan_following`),
state-to-pixel distillation (`distill`), checkpoints, evaluation, and the unattended pipeline of
``flatland-train`` (`pipeline`, its record in the run directory: `stage_log`)."""
