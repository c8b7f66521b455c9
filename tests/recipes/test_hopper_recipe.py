"""The Hopper experiment runner (`python -m recipes.hopper`): statistics, claim check, smoke run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from recipes.hopper.report import claim_check, markdown_table, seed_summary, summarise_returns

ROOT = Path(__file__).resolve().parents[2]


def test_seed_summary_is_over_per_seed_means_with_a_student_t_interval():
    per_seed = {0: [100.0, 300.0], 1: [400.0, 400.0], 2: [700.0, 500.0]}
    s = seed_summary(per_seed)
    means = np.array([200.0, 400.0, 600.0])
    assert s["mean"] == pytest.approx(means.mean())
    assert s["std"] == pytest.approx(means.std(ddof=1))
    assert s["ci95"] == pytest.approx(stats.t.ppf(0.975, 2) * means.std(ddof=1) / np.sqrt(3))
    assert s["n_seeds"] == 3 and s["n_episodes"] == 6


def test_claim_check_measures_the_gain_over_the_best_baseline_per_setting():
    returns = {
        "pacer_bc": {"clean": {0: [1000.0]}, "perturbed": {0: [800.0]}},
        "pacer_wbc": {"clean": {0: [2000.0]}, "perturbed": {0: [500.0]}},
        "pacer": {"clean": {0: [2500.0]}, "perturbed": {0: [1600.0]}},
    }
    claim = claim_check(summarise_returns(returns))
    assert claim["clean"]["best_baseline"] == "pacer_wbc"
    assert claim["clean"]["gain"] == pytest.approx(0.25) and not claim["clean"]["holds"]
    assert claim["perturbed"]["best_baseline"] == "pacer_bc"
    assert claim["perturbed"]["gain"] == pytest.approx(1.0) and claim["perturbed"]["holds"]
    assert "| PACER (paper) | 2500.0 ± n/a [n/a] | 1600.0 ± n/a [n/a] |" in markdown_table(
        summarise_returns(returns)
    )


def test_claim_check_compares_a_pacer_row_with_the_baselines_only():
    returns = {
        "pacer_bc": {"clean": {0: [1000.0]}},
        "pacer_default": {"clean": {0: [3000.0]}},
        "pacer": {"clean": {0: [1500.0]}},
    }
    table = summarise_returns(returns)
    assert claim_check(table)["clean"]["best_baseline"] == "pacer_bc"
    assert claim_check(table, method="pacer_default")["clean"]["gain"] == pytest.approx(2.0)


@pytest.mark.slow
def test_smoke_run_writes_the_results_doc_and_figure(tmp_path):
    work = tmp_path / "work"
    cmd = [sys.executable, "-m", "recipes.hopper", "--smoke", "--work", str(work)]
    cmd += ["--train-backend", "inprocess"]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=900, check=False)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    doc = work / "hopper.md"
    assert doc.exists() and (work / "hopper_returns.png").stat().st_size > 0
    result = json.loads((work / "results.json").read_text())
    from recipes.hopper.experiment import METHODS

    assert set(result["returns"]) == set(METHODS)
    # every PACER row has its own curation, and the default picked a phase and recorded why
    assert set(result["pacer_rows"]) == {"pacer", "pacer_default", "pacer_paper_cyclic"}
    assert result["pacer_rows"]["pacer_paper_cyclic"]["phase"]["method"] == "cyclic"
    assert result["pacer_rows"]["pacer_default"]["phase"]["requested"] == "auto"
    for by_setting in result["returns"].values():
        assert set(by_setting) == {"clean", "perturbed"}
        assert all(
            len(r) == 1 and np.isfinite(r[0]) for per_seed in by_setting.values() for r in per_seed.values()
        )
    assert 0.0 <= result["detection"]["flagged_fraction"] <= 1.0
    text = doc.read_text()
    assert "| PACER (paper) |" in text and "| PACER (default) |" in text and "lerobot-train" in text

    # the same checkpoint also rolls out through the real `lerobot-eval` CLI and the env plugin
    from recipes.hopper.evaluate import lerobot_eval_command, read_lerobot_eval

    ckpt = work / "train" / "pacer_seed0" / "checkpoints" / "last" / "pretrained_model"
    eval_cmd = lerobot_eval_command(ckpt, "perturbed", 1, 100_000, 40, tmp_path / "eval")
    proc = subprocess.run(eval_cmd, cwd=ROOT, capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert len(read_lerobot_eval(tmp_path / "eval")) == 1

    # the PACER variants re-curate the smoke run's demos and add one row each to a table with its baselines
    variants_doc = tmp_path / "variants.md"
    cmd = [sys.executable, "-m", "recipes.hopper.variants", "--main", str(work), "--work", str(tmp_path)]
    proc = subprocess.run(
        [*cmd, "--doc", str(variants_doc)], cwd=ROOT, capture_output=True, text=True, timeout=900, check=False
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    text = variants_doc.read_text()
    assert "| PACER, centred z |" in text and "| BC |" in text and "--phase-horizon 1000" in text


def test_training_budget_is_the_same_number_of_epochs_for_every_method():
    from recipes.hopper.experiment import Plan

    plan = Plan(epochs=10, batch_size=256, rnn_batch_size=64, rnn_stride=16)
    n_frames = 5000
    assert plan.train_steps("pacer", n_frames) == plan.train_steps("pacer_bc", n_frames)
    assert (
        plan.train_steps("pacer", n_frames) * 256
        >= 10 * n_frames
        > (plan.train_steps("pacer", n_frames) - 1) * 256
    )
    rnn_windows = plan.train_steps("pacer_bcrnn", n_frames) * 64
    assert rnn_windows >= 10 * n_frames / 16 > rnn_windows - 64
    assert Plan(steps=7).train_steps("pacer_bcrnn", n_frames) == 7


def test_parallel_training_needs_one_process_per_run():
    from recipes.hopper.experiment import Plan, Runner

    runner = Runner(Plan(jobs=2, train_backend="inprocess"), ROOT / "outputs" / "unused", verbose=False)
    with pytest.raises(ValueError, match="--train-backend lerobot-train"):
        runner.train(n_frames=100)


def test_the_pacer_row_is_named_by_its_curation_when_curate_args_are_not_the_papers():
    """`--curate-args` replaces the paper preset of the "pacer" row: the page must not call that row
    "PACER (paper)" (it did, on the paired check of --repair-detrend of 2026-12-23)."""
    from recipes.hopper.report import row_labels

    assert row_labels()["pacer"] == "PACER (paper)"
    assert row_labels(["--preset", "paper"])["pacer"] == "PACER (paper)"
    assert row_labels(["--repair-detrend"])["pacer"] == "PACER (`pacer-curate --repair-detrend`)"
    assert row_labels([])["pacer"] == "PACER (`pacer-curate`)"
    assert row_labels(["--repair-detrend"])["pacer_default"] == "PACER (default)"
