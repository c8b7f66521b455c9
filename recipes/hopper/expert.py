"""Load the committed Hopper-v4 expert (see `train_expert.py`), or a random stand-in for smoke runs."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

EXPERT_DIR = Path(__file__).parent / "expert"
Policy = Callable[[np.ndarray], np.ndarray]


def expert_record(expert_dir: Path = EXPERT_DIR) -> dict:
    """The JSON written next to the expert (command, seed, steps, measured return)."""
    path = Path(expert_dir) / "expert.json"
    if not path.exists():
        raise FileNotFoundError(f"no expert record at {path}: run `python -m recipes.hopper.train_expert`")
    return json.loads(path.read_text())


def load_expert(expert_dir: Path = EXPERT_DIR) -> Policy:
    """Deterministic expert actions for a (11,) Hopper observation."""
    from stable_baselines3 import PPO, SAC, TD3
    from stable_baselines3.common.base_class import BaseAlgorithm

    zip_path = Path(expert_dir) / "expert.zip"
    if not zip_path.exists():
        raise FileNotFoundError(
            f"no expert at {zip_path}: train it with `python -m recipes.hopper.train_expert` (or use --smoke)"
        )
    algo = expert_record(expert_dir)["algo"]
    algos: dict[str, type[BaseAlgorithm]] = {"sac": SAC, "td3": TD3, "ppo": PPO}
    model = algos[algo].load(zip_path, device="cpu")

    def act(obs: np.ndarray) -> np.ndarray:
        return model.predict(obs, deterministic=True)[0]

    return act


def random_policy(seed: int, dim: int = 3) -> Policy:
    """Uniform random actions in [-1, 1]^dim: stand-in expert for smoke runs without the committed one."""
    rng = np.random.default_rng(seed)
    return lambda obs: rng.uniform(-1.0, 1.0, size=dim)
