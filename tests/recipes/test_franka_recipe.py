"""The Franka wiping recipe: step budgets, seed statistics, and the whole `--smoke` run end to end."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("lerobot_env_pacer_wipe")

from recipes.franka_wipe.experiment import METHODS, summarise, train_steps  # noqa: E402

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


@pytest.mark.slow
def test_smoke_run_writes_the_report_and_both_figures(tmp_path) -> None:
    out, doc = tmp_path / "run", tmp_path / "doc" / "franka_wipe.md"
    cmd = [sys.executable, "-m", "recipes.franka_wipe", "--smoke", "--out", str(out), "--doc", str(doc)]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=1500)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    text = doc.read_text()
    for row in ("| BC |", "| PACER (paper) |", "AUROC", "lerobot-train", "Machine:"):
        assert row in text
    assert (doc.parent / "franka_wipe_demos.png").stat().st_size > 1000
    assert (doc.parent / "franka_wipe_rollouts.png").stat().st_size > 1000
