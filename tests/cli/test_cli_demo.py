"""`pacer-curate demo`: the embedded synthetic dataset, curated through the real CLI path."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from _cli_utils import curation_record, data_table, run_cli

from pacer_curate.config import CurationConfig, PhaseConfig
from pacer_curate.demo import DEMO_MARKER, run_demo

SMALL = dict(
    n_demos=4,
    frames=(30, 45),
    config=CurationConfig(phase=PhaseConfig(steps=30, pairs_per_step=256), bins=12),
)


def test_demo_curates_the_synthetic_dataset_and_scores_detection(tmp_path):
    record = run_demo(tmp_path / "demo", **SMALL).record
    raw, curated = tmp_path / "demo" / "raw", tmp_path / "demo" / "curated"
    truth = data_table(raw).column("ground_truth.corrupted").to_numpy()
    assert 0 < truth.mean() < 0.5  # both classes present: planted segments are short
    assert record == curation_record(curated)
    detection = record["detection"]
    assert {"precision", "recall", "auroc"} <= set(detection)
    weight = data_table(curated).column("pacer.weight").to_numpy()
    flagged = weight < 0.5
    expected_recall = (flagged & (truth > 0.5)).sum() / (truth > 0.5).sum()
    assert detection["recall"] == pytest.approx(expected_recall)
    info = json.loads((raw / "meta" / "info.json").read_text())
    assert info["features"]["ground_truth.corrupted"]["shape"] == [1]


def test_demo_rerun_replaces_its_own_folder_but_not_a_foreign_one(tmp_path):
    out = tmp_path / "demo"
    run_demo(out, **SMALL)
    first = data_table(out / "curated")
    run_demo(out, **SMALL)  # rerunning `make demo` must work
    assert data_table(out / "curated").equals(first)
    assert (out / DEMO_MARKER).is_file()
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "precious.txt").write_text("keep")
    with pytest.raises(ValueError, match="not created by the demo"):
        run_demo(foreign, **SMALL)
    assert (foreign / "precious.txt").read_text() == "keep"


@pytest.mark.slow
def test_demo_command_prints_precision_recall_auroc(tmp_path, capsys):
    assert run_cli(["demo", "--out", tmp_path / "demo", "--quiet"]) == 0
    out = capsys.readouterr().out
    match = re.search(r"precision ([0-9.]+), recall ([0-9.]+), AUROC ([0-9.]+)", out)
    assert match, out
    values = [float(v) for v in match.groups()]
    assert all(0.0 <= v <= 1.0 for v in values)
    record = curation_record(tmp_path / "demo" / "curated")
    assert np.isclose(record["detection"]["auroc"], values[2], atol=5e-4)
