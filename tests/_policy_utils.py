"""Helpers for the policy tests: a tiny curated LeRobot dataset and a `lerobot-train` runner."""

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets import LeRobotDataset
from safetensors.torch import load_file

LEROBOT_TRAIN = Path(sys.executable).parent / "lerobot-train"


@dataclass
class TinyDemos:
    """Arrays of a tiny demo set: the clean action is the tangent of a circle; some frames corrupted."""

    state: np.ndarray  # (N, 2)
    action: np.ndarray  # (N, 2) executed (corrupted where `corrupted`)
    clean_action: np.ndarray  # (N, 2)
    episode_index: np.ndarray  # (N,)
    corrupted: np.ndarray  # (N,) bool
    phase: np.ndarray  # (N,)


def make_tiny_demos(n_episodes: int = 4, length: int = 24, offset: float = 1.5, seed: int = 0) -> TinyDemos:
    """Circle-following demos; episodes 0 and 2 get a biased action on frames [8, 14)."""
    rng = np.random.default_rng(seed)
    states, actions, clean, episodes, corrupted, phases = [], [], [], [], [], []
    for e in range(n_episodes):
        theta = np.linspace(0.0, 1.5 * np.pi, length) + rng.normal(0.0, 0.02, length)
        state = np.stack([np.cos(theta), np.sin(theta)], axis=1)
        tangent = np.stack([-np.sin(theta), np.cos(theta)], axis=1) * 0.5
        bad = np.zeros(length, dtype=bool)
        if e % 2 == 0:
            bad[8:14] = True
        action = tangent + bad[:, None] * np.array([offset, -offset])
        states.append(state)
        actions.append(action)
        clean.append(tangent)
        episodes.append(np.full(length, e))
        corrupted.append(bad)
        phases.append(np.linspace(0.0, 1.0, length))
    cat = np.concatenate
    return TinyDemos(cat(states), cat(actions), cat(clean), cat(episodes), cat(corrupted), cat(phases))


def write_dataset(
    root: Path,
    demos: TinyDemos,
    *,
    weight: np.ndarray | None = None,
    target: np.ndarray | None = None,
    curated: bool = True,
    replace_action: bool = False,
    repo_id: str = "local/tiny",
) -> Path:
    """Write `demos` as a LeRobot v3 dataset; with `curated`, add the PACER and ground-truth columns.

    Defaults: weight 0.05 on corrupted frames (1 elsewhere), target = clean action. `replace_action`
    mimics `pacer-curate --replace-action`: `action` = target, `pacer.action_raw` = executed action.
    """
    vec = {"dtype": "float32", "shape": (2,), "names": ["x", "y"]}
    scalar = {"dtype": "float32", "shape": (1,), "names": None}
    features = {"observation.state": vec, "action": vec}
    if curated:
        features |= {
            "pacer.phase": scalar,
            "pacer.weight": scalar,
            "pacer.action": vec,
            "ground_truth.corrupted": scalar,
        }
        weight = np.where(demos.corrupted, 0.05, 1.0) if weight is None else weight
        target = demos.clean_action if target is None else target
    if replace_action:
        features["pacer.action_raw"] = vec
    dataset = LeRobotDataset.create(repo_id, fps=10, features=features, root=root, use_videos=False)
    for e in np.unique(demos.episode_index):
        for i in np.flatnonzero(demos.episode_index == e):
            frame = {
                "observation.state": demos.state[i].astype(np.float32),
                "action": (target if replace_action else demos.action)[i].astype(np.float32),
                "task": "follow the circle",
            }
            if replace_action:
                frame["pacer.action_raw"] = demos.action[i].astype(np.float32)
            if curated:
                frame |= {
                    "pacer.phase": np.array([demos.phase[i]], dtype=np.float32),
                    "pacer.weight": np.array([weight[i]], dtype=np.float32),
                    "pacer.action": target[i].astype(np.float32),
                    "ground_truth.corrupted": np.array([float(demos.corrupted[i])], dtype=np.float32),
                }
            dataset.add_frame(frame)
        dataset.save_episode()
    dataset.finalize()
    return root


OFFLINE_ENV = {"HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1", "WANDB_MODE": "offline"}

# Runs several `lerobot-train` / `lerobot-eval` command lines through LeRobot's own console-script entry
# points (`lerobot.scripts.lerobot_train:main`, `lerobot.scripts.lerobot_eval:main`, which discover the
# plugins) in ONE fresh interpreter, so the ~20-30 s import of lerobot is paid once instead of per run.
_RUNNER = """
import importlib, json, sys
runs_file, results_file = sys.argv[1], sys.argv[2]
scripts = {"lerobot-train": "lerobot.scripts.lerobot_train", "lerobot-eval": "lerobot.scripts.lerobot_eval"}
results = []
for script, *argv in json.load(open(runs_file)):
    sys.argv = [script, *argv]
    try:
        importlib.import_module(scripts[script]).main()
        results.append({"ok": True, "error": ""})
    except BaseException as exc:  # draccus exits with SystemExit on bad arguments
        results.append({"ok": False, "error": f"{type(exc).__name__}: {exc}"})
    json.dump(results, open(results_file, "w"))
"""


def train_args(dataset_root: Path, output_dir: Path, *args: str, steps: int = 3) -> list[str]:
    """`lerobot-train` arguments for a tiny offline CPU run (batch 16, no workers, no wandb)."""
    return [
        "--dataset.repo_id=local/tiny",
        f"--dataset.root={dataset_root}",
        f"--output_dir={output_dir}",
        f"--steps={steps}",
        "--batch_size=16",
        "--num_workers=0",
        "--log_freq=1",
        f"--save_freq={steps}",
        "--seed=0",
        "--wandb.enable=false",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        *args,
    ]


def lerobot_train(*argv: str, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run the `lerobot-train` executable once (its exit code and output are returned)."""
    env = {**os.environ, **OFFLINE_ENV}
    return subprocess.run(
        [str(LEROBOT_TRAIN), *argv], capture_output=True, text=True, env=env, timeout=timeout
    )


def lerobot_many(runs: list[list[str]], workdir: Path, timeout: float = 900) -> list[dict]:
    """Run each `[script, *argv]` of `runs` ("lerobot-train" or "lerobot-eval"), in order, in one subprocess.

    Returns one {"ok": bool, "error": str} per run; raises if the subprocess itself failed.
    """
    runs_file, results_file = workdir / "runs.json", workdir / "results.json"
    runs_file.write_text(json.dumps(runs))
    env = {**os.environ, **OFFLINE_ENV}
    proc = subprocess.run(
        [sys.executable, "-c", _RUNNER, str(runs_file), str(results_file)],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
    )
    results = json.loads(results_file.read_text()) if results_file.exists() else []
    if len(results) != len(runs):
        raise AssertionError(f"lerobot runner crashed ({proc.returncode}):\n{proc.stderr[-4000:]}")
    return results


def pretrained_dir(output_dir: Path, checkpoint: str = "last") -> Path:
    return output_dir / "checkpoints" / checkpoint / "pretrained_model"


def trained_params(output_dir: Path, checkpoint: str = "last") -> dict[str, torch.Tensor]:
    return load_file(pretrained_dir(output_dir, checkpoint) / "model.safetensors")


def build_in_process(root: Path, policy_type: str, **config_overrides):
    """(policy, preprocessed full-dataset batch, postprocessor) built the way lerobot-train builds them."""
    import lerobot_policy_pacer  # noqa: F401  (registers the policy types)
    from lerobot.datasets import LeRobotDatasetMetadata, resolve_delta_timestamps
    from lerobot.policies.factory import make_policy, make_policy_config, make_pre_post_processors
    from torch.utils.data import default_collate

    meta = LeRobotDatasetMetadata("local/tiny", root=root)
    cfg = make_policy_config(policy_type, device="cpu", push_to_hub=False, **config_overrides)
    policy = make_policy(cfg, ds_meta=meta)
    pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    dataset = LeRobotDataset("local/tiny", root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta))
    batch = pre(default_collate([dataset[i] for i in range(len(dataset))]))
    return policy, batch, post


def fit(policy, batch: dict, steps: int = 300, lr: float = 1e-2) -> None:
    """Full-batch Adam on `policy.forward(batch)` (a quick in-process fit)."""
    optimizer = torch.optim.Adam(policy.parameters(), lr=lr)
    policy.train()
    for _ in range(steps):
        loss, _ = policy.forward(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
