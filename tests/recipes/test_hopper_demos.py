"""Imperfect Hopper demonstrations (recipes/hopper/demos.py): perturbation injection, dataset layout."""

from __future__ import annotations

import json

import numpy as np
from lerobot_env_pacer_hopper import PerturbationSpec

from recipes.hopper.demos import rollout_demo, summarise, write_dataset

SPEC = PerturbationSpec(rate=150.0, min_len=3, max_len=5, magnitude=(0.4, 0.5), max_joints=2)


def gentle_policy(obs: np.ndarray) -> np.ndarray:
    """A deterministic stand-in expert whose actions stay in [-0.4, 0.4] (no clipping ambiguity)."""
    return 0.4 * np.tanh(obs[2:5])


def test_ground_truth_marks_exactly_the_frames_whose_recorded_action_was_perturbed():
    demo = rollout_demo(gentle_policy, seed=1, spec=SPEC, episode_length=200)
    changed = np.any(np.abs(demo.action - demo.expert_action) > 1e-6, axis=1)
    assert demo.corrupted.any()
    np.testing.assert_array_equal(demo.corrupted, changed)
    assert len(demo.state) == len(demo.action) == len(demo.corrupted)


def test_early_terminations_are_kept_and_counted():
    demos = [rollout_demo(lambda obs: np.ones(3), seed=s, spec=SPEC, episode_length=300) for s in range(2)]
    assert all(d.terminated and len(d.action) < 300 for d in demos)
    assert summarise(demos)["n_terminated_early"] == 2


def test_dataset_has_the_contract_columns(tmp_path):
    demos = [rollout_demo(gentle_policy, seed=s, spec=SPEC, episode_length=25) for s in range(2)]
    write_dataset(demos, tmp_path / "ds")
    info = json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())
    features = info["features"]
    assert features["observation.state"]["shape"] == [11]
    assert features["action"]["shape"] == [3]
    assert features["ground_truth.corrupted"] == {"dtype": "float32", "shape": [1], "names": None}
    assert info["total_episodes"] == 2
    assert info["total_frames"] == sum(len(d.action) for d in demos)
    import pyarrow.parquet as pq

    table = pq.read_table(next((tmp_path / "ds" / "data").rglob("*.parquet")))
    truth = np.asarray(table.column("ground_truth.corrupted").to_pylist(), dtype=np.float32).reshape(-1)
    np.testing.assert_array_equal(truth, np.concatenate([d.corrupted for d in demos]).astype(np.float32))
