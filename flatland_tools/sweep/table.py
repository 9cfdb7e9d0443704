"""The sweep's table: ``flatland-eval`` over every finished trial on the test layouts, one column
per trial, then one column per setting with the mean ± std over *all* its seeds.

A failed trial (its process kept failing, or its run cannot be evaluated) keeps its column, with
its error in the ``status`` row, and enters its setting's mean as a run with 0% overall success:
a seed that crashes is a seed that did not solve the task, and leaving it out would raise the mean
on exactly the settings that break. Its sub-task and step cells are missing (``—``) and are left
out of those means; ``(n/N runs)`` in a cell says how many runs had a value. Beside success: each
trial's wall-clock and env steps (its ``summary.json``), with their mean ± std over the finished
trials of the setting.

A finished run that flatland-eval refuses (e.g. one resumed after a crash: see the sweep's report)
is shown with its own evaluate stage's result when that measured the same test layouts, and its
status says so.

Writes ``SWEEP_DIR/table.md`` and ``SWEEP_DIR/table.json``; ``flatland-eval``'s own output (its
tables, figures and episode GIF of the finished trials) goes to ``SWEEP_DIR/eval/``.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

from flatland_tools.sweep.attempts import Attempts, failure_text
from flatland_tools.sweep.plan import SweepPlan, TrialSpec
from flatland_tools.sweep.progress import read_progress, read_summary

EVAL_CODE = "from flatland_tools.cli import eval_main; import sys; eval_main(sys.argv[1:])"
FAILED_MEAN_NOTE = (
    "A failed trial enters its setting's mean with 0% overall success; its missing sub-task and step "
    "figures are left out of those means ((n/N runs) says how many runs had one)."
)


def evaluate_trials(
    plan: SweepPlan, trials: list[TrialSpec], episodes: int
) -> tuple[dict[str, dict[str, Any]], dict[str, str], dict[str, str]]:
    """``flatland-eval`` over the run directories of `trials` on `episodes` test layouts: (trial
    name -> its row of ``tables.json``, trial name -> error for those it could not evaluate, trial
    name -> note for those evaluated otherwise). One call for all; if it fails, one call per trial
    so that one broken run fails alone. A run that flatland-eval refuses but whose own evaluate
    stage measured the same test layouts (``eval.json``, same episodes) gets that row, with a note."""
    rows: dict[str, dict[str, Any]] = {}
    errors: dict[str, str] = {}
    notes: dict[str, str] = {}
    if not trials:
        return rows, errors, notes
    out = plan.sweep_dir / "eval"
    if _run_eval(plan, trials, out, episodes) == 0:
        return _rows(out, trials), errors, notes
    for trial in trials:
        folder = out / "per_trial" / trial.name
        if _run_eval(plan, [trial], folder, episodes) == 0:
            rows.update(_rows(folder, [trial]))
            continue
        why = "flatland-eval: " + failure_text(2, plan.sweep_dir / "logs" / "eval.log").split(": ", 1)[-1]
        own = own_evaluation(Path(trial.run_dir), episodes)
        if own is None:
            errors[trial.name] = why
        else:
            rows[trial.name] = own
            notes[trial.name] = f"the run's own evaluate stage (eval.json, same test layouts): {why}"
    return rows, errors, notes


def own_evaluation(run_dir: Path, episodes: int) -> dict[str, Any] | None:
    """The row of the run's own evaluate stage (``eval.json``: its sequence and the DDQN's greedy
    one on the first test layouts, as flatland-eval measures them) if it used `episodes` test
    layouts from flatland-eval's first one; None otherwise."""
    from flatland_tools.spec.layout_ranges import TEST

    try:
        data = json.loads((run_dir / "eval.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("episodes") != episodes or data.get("first_seed") != TEST.seed(0):
        return None
    greedy = data.get("manager_greedy") or {}
    row = {k: v for k, v in data.items() if k not in ("per_episode", "manager_greedy", "layouts", "first_seed")}
    row["greedy_overall_success"] = greedy.get("overall_success")
    row["greedy_sequence"] = greedy.get("sequence", [])
    return row


def _run_eval(plan: SweepPlan, trials: list[TrialSpec], out: Path, episodes: int) -> int:
    command = [sys.executable, "-c", EVAL_CODE, *(t.run_dir for t in trials)]
    command += ["--out", str(out), "--episodes", str(episodes), "--no-baselines"]
    log = plan.sweep_dir / "logs" / "eval.log"
    with log.open("ab") as fh:
        fh.write(f"\n=== attempt flatland-eval {' '.join(command[3:])}\n".encode())
        fh.flush()
        return subprocess.run(command, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL).returncode


def _rows(out: Path, trials: list[TrialSpec]) -> dict[str, dict[str, Any]]:
    """Each trial's per-run column of ``out/tables.json`` (flatland-eval names it ``<folder> (inputs)``)."""
    tables = json.loads((out / "tables.json").read_text())
    rows = {}
    for trial in trials:
        found = [k for k, v in tables.items() if k.startswith(f"{trial.name} (") and not v.get("aggregate")]
        if found:
            rows[trial.name] = tables[found[0]]
    return rows


def failed_row(finished_rows: list[dict[str, Any]], episodes: int) -> dict[str, Any]:
    """A failed trial's row for its setting's mean: 0 overall success (every overall success figure
    that the evaluated rows have), nothing else."""
    row: dict[str, Any] = {
        "sequence": [],
        "episodes": episodes,
        "overall_success": 0.0,
        "subtask_success": [],
        "subtask_steps_mean": [],
        "subtask_steps_std": [],
        "overall_steps_mean": float("nan"),
        "overall_steps_std": float("nan"),
    }
    for other in finished_rows:
        for key in other:
            if key.endswith("overall_success"):
                row[key] = 0.0
    return row


def _shown_failed_row(episodes: int) -> dict[str, Any]:
    """A failed trial's own column: no figure at all."""
    return {**failed_row([], episodes), "overall_success": None}


def _stats(values: list[float]) -> tuple[float | None, float | None, int]:
    present = [float(v) for v in values if isinstance(v, int | float) and math.isfinite(v)]
    if not present:
        return None, None, 0
    mean = sum(present) / len(present)
    return mean, math.sqrt(sum((v - mean) ** 2 for v in present) / len(present)), len(present)


def build_table(plan: SweepPlan, tune_errors: dict[str, str], episodes: int) -> tuple[str, dict[str, Any]]:
    """(markdown, JSON data) of the sweep's table; also written to ``table.md``/``table.json``."""
    from flatland_tools import runs
    from flatland_tools.report.tables import aggregate, sequences, table1

    done = [t for t in plan.trials if read_progress(Path(t.run_dir)).done]
    rows, eval_errors, eval_notes = evaluate_trials(plan, done, episodes)
    info: dict[str, dict[str, Any]] = {}
    for trial in plan.trials:
        summary = read_summary(Path(trial.run_dir)) if trial.name in rows else None
        error = eval_errors.get(trial.name) or (None if trial.name in rows else _error(plan, trial, tune_errors))
        info[trial.name] = {
            "setting": trial.setting,
            "seed": trial.seed,
            "status": "done" if error is None else "failed",
            "error": error,
            "attempts": _launches(plan, trial),
            "wall_s": summary.get("wall_s") if summary else None,
            "env_steps": summary.get("env_steps") if summary else None,
            "run_dir": trial.run_dir,
            "evaluated_by": eval_notes.get(trial.name, "flatland-eval") if trial.name in rows else None,
        }
    evaluated = list(rows.values())
    shown: dict[str, dict[str, Any]] = {}
    for trial in plan.trials:
        shown[trial.name] = rows.get(trial.name) or _shown_failed_row(episodes)
    settings: dict[str, dict[str, Any]] = {}
    for setting in plan.settings:
        members = [t for t in plan.trials if t.setting == setting.label]
        names = [t.name for t in members]
        column = f"{setting.label} ({_seeds(len(members))})"
        row = aggregate(names, [rows.get(n) or failed_row(evaluated, episodes) for n in names])
        for key in ("wall_s", "env_steps"):
            mean, std, n = _stats([info[n][key] for n in names if info[n][key] is not None])
            row[key], row[f"{key}_std"], row[f"{key}_n"] = mean, std, n
        row["failed"] = sum(info[n]["status"] == "failed" for n in names)
        shown[column] = row
        settings[setting.label] = {"column": column, "values": setting.values, **row}
    markdown = _markdown(plan, shown, info, settings, table1, sequences)
    data = {"trials": {n: {**info[n], "eval": rows.get(n)} for n in info}, "settings": settings}
    data["failed_trials_in_mean"] = FAILED_MEAN_NOTE
    data["episodes"] = episodes
    runs.atomic_write_bytes(plan.sweep_dir / "table.md", markdown.encode())
    runs.write_json(plan.sweep_dir / "table.json", data)
    return markdown, data


def _markdown(
    plan: SweepPlan,
    shown: dict[str, dict[str, Any]],
    info: dict[str, dict[str, Any]],
    settings: dict[str, dict[str, Any]],
    table1: Any,
    sequences: Any,
) -> str:
    """Table 1 (success per sub-task and overall) of every column, with rows for the status,
    wall-clock, env steps and attempts of each trial and their means per setting."""
    by_column = {s["column"]: s for s in settings.values()}
    extra = {
        "setting": lambda n: info[n]["setting"] if n in info else "",
        "seed": lambda n: str(info[n]["seed"]) if n in info else _seeds(by_column[n]["runs"]),
        "status": lambda n: _status(info[n]) if n in info else f"{by_column[n]['failed']} failed",
        "wall-clock (min)": lambda n: _minutes(info, by_column, n),
        "env steps": lambda n: _steps(info, by_column, n),
        "attempts": lambda n: str(info[n]["attempts"]) if n in info else "",
    }
    body = table1(shown, None).rstrip("\n")
    for label, cell in extra.items():
        body += "\n| " + " | ".join([f"**{label}**", *(_cell(cell(n)) for n in shown)]) + " |"
    legend = sequences({n: r for n, r in shown.items() if n not in info or info[n]["status"] == "done"})
    return (
        f"# Sweep {plan.sweep_dir.name}: {len(plan.trials)} trials, success on the test layouts\n\n"
        f"{body}\n\n{FAILED_MEAN_NOTE}\n\n{legend}"
    )


STATUS_CHARS = 200
"""A status cell's length at most (table.json keeps the whole error)."""


def _status(info: dict[str, Any]) -> str:
    if info["status"] == "failed":
        text = f"failed: {info['error']}"
    elif info["evaluated_by"] == "flatland-eval":
        text = "done"
    else:
        text = f"done; evaluated by {info['evaluated_by']}"
    return text if len(text) <= STATUS_CHARS else text[: STATUS_CHARS - 1] + "…"


def _minutes(info: dict[str, Any], by_column: dict[str, Any], name: str) -> str:
    if name in info:
        wall = info[name]["wall_s"]
        return "—" if wall is None else f"{wall / 60:.1f}"
    row = by_column[name]
    if row["wall_s"] is None:
        return "—"
    return f"{row['wall_s'] / 60:.1f} ± {row['wall_s_std'] / 60:.1f}" + _of(row["wall_s_n"], row["runs"])


def _steps(info: dict[str, Any], by_column: dict[str, Any], name: str) -> str:
    if name in info:
        steps = info[name]["env_steps"]
        return "—" if steps is None else f"{steps:,}"
    row = by_column[name]
    if row["env_steps"] is None:
        return "—"
    return f"{row['env_steps']:,.0f} ± {row['env_steps_std']:,.0f}" + _of(row["env_steps_n"], row["runs"])


def _seeds(n: int) -> str:
    return f"{n} seed" if n == 1 else f"{n} seeds"


def _of(n: int, total: int) -> str:
    return "" if n >= total else f" ({n}/{total} runs)"


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _launches(plan: SweepPlan, trial: TrialSpec) -> int:
    return Attempts(plan.sweep_dir / "attempts" / f"{trial.name}.json").count


def _error(plan: SweepPlan, trial: TrialSpec, tune_errors: dict[str, str]) -> str:
    """Why `trial` did not finish: its last attempt's error, else Tune's, else that it never ran."""
    error = Attempts(plan.sweep_dir / "attempts" / f"{trial.name}.json").last_error()
    return error or tune_errors.get(trial.name) or "the trial did not run to the end"
