"""The Franka wiping recipe: step budgets, seed statistics, and the whole `--smoke` run end to end."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("lerobot_env_pacer_wipe")

from recipes.franka_wipe.__main__ import config_from, parse  # noqa: E402
from recipes.franka_wipe.experiment import FULL_CIRCLE, METHODS, run, summarise, train_steps  # noqa: E402

REPO = Path(__file__).resolve().parents[2]


def test_every_method_gets_the_same_number_of_epochs() -> None:
    lengths = [150] * 10
    by_type = {m.policy_type: train_steps(m, lengths, epochs=240) for m in METHODS}
    assert by_type["pacer"] == by_type["pacer_bc"] == (8192, 240)  # 1500 frames: one full batch per epoch
    windows = 10 * ((150 - 32) // 16 + 1)
    assert by_type["pacer_bcrnn"] == (64, 240 * math.ceil(windows / 64))


def test_summary_is_over_per_seed_means_with_the_papers_ci() -> None:
    def seed(rmses):
        rows = [{"rmse": r, "max_dev": 2 * r, "progress": 1.0, "is_success": True} for r in rmses]
        return {"rollouts": rows}

    s = summarise([seed([0.1, 0.3]), seed([0.2, 0.2]), seed([0.4, 0.4])])
    per_seed = np.array([0.2, 0.2, 0.4])
    assert s["rmse"]["per_seed"] == pytest.approx(per_seed.tolist())
    assert s["rmse"]["std"] == pytest.approx(per_seed.std(ddof=1))
    assert s["rmse"]["ci95"] == pytest.approx(1.96 * per_seed.std(ddof=1) / math.sqrt(3))
    assert s["max_dev"]["mean"] == pytest.approx(2 * per_seed.mean())


def test_rows_default_and_paper_curations() -> None:
    by_name = {m.name: m for m in METHODS + FULL_CIRCLE}
    assert "PACER (recovery)" not in by_name
    assert by_name["PACER (default)"].curation == "default" and by_name["PACER (paper)"].curation == "paper"
    for name in ("BC, full circle", "PACER (default), full circle", "PACER (paper), full circle"):
        assert by_name[name].full_circle and by_name[name].arc_fraction == 1.0
        open_arc, full = by_name[name.removesuffix(", full circle")], by_name[name]
        assert (open_arc.policy_type, open_arc.curation) == (full.policy_type, full.curation)
        assert open_arc.arc_fraction == 0.9


def test_cli_seeds_and_skips() -> None:
    cfg = config_from(parse(["--seeds", "0", "1", "2", "--ablation-seeds", "--full-circle-seeds", "0", "1"]))
    assert cfg.seeds == (0, 1, 2) and cfg.ablation_seeds == () and not cfg.ablations
    assert cfg.full_circle_seeds == (0, 1) and cfg.full_circle == FULL_CIRCLE
    cfg = config_from(parse(["--no-full-circle", "--ablation-seeds", "0"]))
    assert cfg.full_circle_seeds == () and not cfg.full_circle and cfg.ablation_seeds == (0,)
    assert cfg.demo_config(full_circle=True).arc_fraction == 1.0 and cfg.demo_config().arc_fraction == 0.9
    cfg = config_from(parse(["--smoke"]))
    assert [m.name for m in cfg.methods] == ["BC", "PACER (paper)", "PACER (default)"]
    assert cfg.full_circle == FULL_CIRCLE and cfg.full_circle_seeds == (0,)


def test_variants_run_only_when_named_and_curate_with_their_own_options() -> None:
    """--methods 'PACER (--no-repair-detrend)' ...: a variant row (the default of 2026-12-17 to 12-24),
    trained and rolled out as the default's row is, on its own curation; never part of a plain run."""
    from recipes.franka_wipe.experiment import CURATIONS, VARIANTS

    plain = config_from(parse([]))
    assert not {v.name for v in VARIANTS} & {m.name for m in (*plain.methods, *plain.full_circle)}
    names = ["PACER (default)", "PACER (--no-repair-detrend)", "PACER (--no-repair-detrend), full circle"]
    cfg = config_from(parse(["--methods", *names, "PACER (default), full circle"]))
    assert [m.name for m in cfg.methods] == names[:2]
    assert [m.name for m in cfg.full_circle] == ["PACER (default), full circle", names[2]]
    assert {m.curation for m in (*cfg.methods, *cfg.full_circle)} == {"default", "consensus_repair"}
    assert CURATIONS["consensus_repair"] == ("--no-repair-detrend",)
    no_circle = config_from(parse(["--methods", *names, "--no-full-circle"]))
    assert [m.name for m in no_circle.methods] == names[:2] and not no_circle.full_circle


def test_report_handles_skipped_ablations_and_full_circle(tmp_path) -> None:
    from recipes.franka_wipe.experiment import ABLATIONS
    from recipes.franka_wipe.report import write_report

    cfg = config_from(parse(["--ablation-seeds", "--no-full-circle"]))
    result = {
        "rows": [],
        "methods": [m.name for m in METHODS],
        "ablations": [m.name for m in ABLATIONS],
        "full_circle": [m.name for m in FULL_CIRCLE],
        "ablation_seeds": [],
        "full_circle_seeds": [],
        "summary": {},
        "results": {},
        "quality": {},
        "quality_full_circle": {},
        "curate_commands": {},
        "curate_commands_full_circle": {},
        "wall_s": 1.0,
    }
    text = write_report(result, cfg, "python -m recipes.franka_wipe", tmp_path / "r.md")
    assert "## Full-circle demonstrations" in text and "`--no-full-circle`" in text
    assert "| PACER, centred z | not run |" in text and "empty `--ablation-seeds`" in text


@pytest.mark.slow
def test_smoke_run_writes_the_report_and_both_figures(tmp_path) -> None:
    out, doc = tmp_path / "run", tmp_path / "doc" / "franka_wipe.md"
    cmd = [sys.executable, "-m", "recipes.franka_wipe", "--smoke", "--out", str(out), "--doc", str(doc)]
    cmd += ["--jobs", "2"]  # the six trainings overlap: 3.8 min instead of 6.1 on the 2-core box
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=1500)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    text = doc.read_text()
    for row in ("| BC |", "| PACER (paper) |", "| PACER (default) |", "AUROC", "lerobot-train", "Machine:"):
        assert row in text
    full = text.split("## Full-circle demonstrations", 1)[1].split("\n## ", 1)[0]
    for row in ("| BC, full circle |", "| PACER (default), full circle |", "| PACER (paper), full circle |"):
        assert row in full and f"{row} not run" not in full
    assert "| default | aligned" in full or "| default | cyclic" in full  # auto saw the revisit
    assert "| paper | learned" in full
    assert "full circle" in text.split("## Training commands", 1)[1]
    for png in ("franka_wipe_demos.png", "franka_wipe_demos_full_circle.png", "franka_wipe_rollouts.png"):
        assert (doc.parent / png).stat().st_size > 1000

    # the same run again (in this process, without the figures and report): every stage's inputs hold,
    # so nothing is generated, curated, trained or rolled out again, and the results are the recorded ones
    cfg = config_from(parse(["--smoke", "--out", str(out)]))
    said: list[str] = []
    cfg.say = said.append  # type: ignore[method-assign]
    again = run(cfg)
    assert said == []
    first = json.loads((out / "eval" / "pacer__default" / "seed0.json").read_text())
    assert again["results"]["PACER (default)"][0]["rollouts"] == first["rollouts"]
