"""The expert recipe (recipes/hopper/train_expert.py) writes a loadable model and its training record."""

from __future__ import annotations

import json

import numpy as np

from recipes.hopper.expert import expert_record, load_expert
from recipes.hopper.train_expert import main


def test_train_expert_saves_a_loadable_model_with_its_record(tmp_path):
    out = tmp_path / "expert"
    main(
        ["--steps", "200", "--eval-every", "100", "--eval-episodes", "1", "--out", str(out)]
        + ["--work", str(tmp_path / "ckpt"), "--seed", "3"]
    )
    record = json.loads((out / "expert.json").read_text())
    assert record["seed"] == 3 and record["steps"] == 200 and record["algo"] == "sac"
    assert len(record["returns"]) == 10 and record["mean_return"] == np.mean(record["returns"])
    assert "--seed 3" in record["command"]
    assert expert_record(out)["env"] == "Hopper-v4"
    act = load_expert(out)
    assert np.asarray(act(np.zeros(11, dtype=np.float32))).shape == (3,)


def test_resumed_training_counts_the_checkpoints_earlier_steps(tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    common = ["--eval-every", "100", "--eval-episodes", "1", "--seed", "4"]
    main(["--steps", "200", "--out", str(first), "--work", str(tmp_path / "w1"), *common])
    main(
        ["--steps", "150", "--resume-from", str(first / "expert.zip"), "--trained-steps", "200"]
        + ["--out", str(second), "--work", str(tmp_path / "w2"), *common]
    )
    record = expert_record(second)
    assert record["steps"] == 350 and "--resume-from" in record["command"]
    assert np.asarray(load_expert(second)(np.zeros(11, dtype=np.float32))).shape == (3,)
