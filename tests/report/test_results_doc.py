"""docs/results.md = the hand-written intro + one generated section per eval folder."""

from __future__ import annotations

from pathlib import Path

import pytest

from flatland_tools.report.results_doc import MARKER, build_results_doc, main, write_results_doc

SECTIONS = (("pymunk", "On pymunk"), ("pybullet-finetuned", "Fine-tuned"))


def _fake_eval(folder: Path) -> None:
    folder.mkdir(parents=True)
    (folder / "table1.md").write_text("| sub-task | run |\n|---|---|\n| **overall** | 50.0% |\n")
    (folder / "table2.md").write_text("| sub-task | run |\n|---|---|\n| **overall** | 12.0 ± 1.0 |\n")
    (folder / "command.txt").write_text("flatland-eval runs/a --episodes 3 --out docs/eval/pymunk\n")
    (folder / "fig4_rewards.png").write_bytes(b"png")
    (folder / "episode_success.gif").write_bytes(b"gif")


def test_sections_for_existing_evals_and_not_run_for_missing(tmp_path: Path) -> None:
    docs = tmp_path / "docs"
    _fake_eval(docs / "eval" / "pymunk")
    text = build_results_doc("# Results\n\nhand-written\n", docs / "eval", docs, SECTIONS)
    intro, generated = text.split(MARKER)
    assert intro == "# Results\n\nhand-written\n\n"
    assert "## On pymunk" in generated and "flatland-eval runs/a --episodes 3" in generated
    assert "| **overall** | 50.0% |" in generated and "| **overall** | 12.0 ± 1.0 |" in generated
    assert "![fig4_rewards](eval/pymunk/fig4_rewards.png)" in generated
    assert "![episode_success](eval/pymunk/episode_success.gif)" in generated
    assert "## Fine-tuned\n\nNot run (no `eval/pybullet-finetuned/table1.md`)" in generated


def test_write_is_idempotent_and_main_reports_a_missing_intro(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    docs = tmp_path / "docs"
    _fake_eval(docs / "eval" / "pymunk")
    (docs / "results_intro.md").write_text("# Results\n")
    out = write_results_doc(docs / "results_intro.md", docs / "eval", docs / "results.md", SECTIONS)
    first = out.read_text()
    write_results_doc(docs / "results_intro.md", docs / "eval", docs / "results.md", SECTIONS)
    assert out.read_text() == first and first.startswith("# Results\n\n" + MARKER)
    with pytest.raises(SystemExit) as exc:
        main(["--intro", str(tmp_path / "missing.md"), "--evals", str(docs / "eval"), "--out", str(tmp_path / "r.md")])
    assert exc.value.code == 2
    assert "missing.md does not exist" in capsys.readouterr().err
    assert not (tmp_path / "r.md").exists()


def test_default_sections_are_the_eval_folders_by_name(tmp_path: Path) -> None:
    docs = tmp_path / "docs"
    _fake_eval(docs / "eval" / "zeta")
    _fake_eval(docs / "eval" / "alpha")
    (docs / "eval" / "notes.txt").write_text("not a folder")
    generated = build_results_doc("# R\n", docs / "eval", docs).split(MARKER)[1]
    alpha = generated.index("## flatland-eval tables and figures: alpha")
    assert alpha < generated.index("## flatland-eval tables and figures: zeta")
    assert "notes" not in generated
    assert build_results_doc("# R\n", tmp_path / "none", docs).endswith(MARKER + "\n\n")
