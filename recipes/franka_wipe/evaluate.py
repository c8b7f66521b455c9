"""Roll out trained policies in the wiping env, in-process (the same env code as ``lerobot-eval``).

``lerobot-eval --env.type=pacer_wipe`` gives the same rollouts (it calls the same ``WipeEnv``); the recipe
runs them in-process to avoid one LeRobot start-up per model on a 2-core CPU.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from lerobot_env_pacer_wipe.config import PacerWipeEnvConfig
from lerobot_env_pacer_wipe.env import WipeEnv

ROLLOUT_SEED0 = 1000
"""Env seed of the first rollout; rollout k uses ROLLOUT_SEED0 + k for every method (common start states)."""


def load_policy(pretrained: Path):
    """Policy and its pre/post-processors from a ``lerobot-train`` checkpoint folder (CPU)."""
    import lerobot_policy_pacer  # noqa: F401  (registers the policy types)
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    cfg = PreTrainedConfig.from_pretrained(str(pretrained))
    cfg.pretrained_path = Path(pretrained)
    cfg.device = "cpu"
    policy = make_policy(cfg=cfg, env_cfg=PacerWipeEnvConfig())
    policy.eval()
    pre, post = make_pre_post_processors(
        policy_cfg=cfg,
        pretrained_path=str(pretrained),
        preprocessor_overrides={"device_processor": {"device": "cpu"}},
    )
    return policy, pre, post


def rollout(env: WipeEnv, policy, pre, post, seed: int) -> tuple[np.ndarray, dict]:
    """One episode from the demonstrations' start distribution; returns the EE path and its metrics."""
    from lerobot.envs.utils import preprocess_observation

    obs, _ = env.reset(seed=seed)
    policy.reset()
    info: dict = {}
    while True:
        batch = preprocess_observation(obs)
        batch["task"] = [env.task_description]
        batch = pre(batch)
        with torch.inference_mode():
            action = policy.select_action(batch)
        action = post(action)
        obs, _, terminated, truncated, info = env.step(action.reshape(-1).cpu().numpy())
        if terminated or truncated:
            break
    metrics = {k: info[k] for k in ("rmse", "max_dev", "progress", "is_success")}
    return env.path(), metrics


def evaluate_checkpoint(
    pretrained: Path, n_rollouts: int, episode_length: int, arc_fraction: float = 0.9
) -> dict:
    """Rollouts of one checkpoint: per-rollout metrics and paths (lists, JSON-ready).

    ``arc_fraction`` is the arc the policy was shown (1.0: the full circle): the episode ends when it is
    swept, and progress is measured against it (``lerobot-eval``: ``--env.arc_fraction``).
    """
    torch.set_num_threads(1)
    policy, pre, post = load_policy(pretrained)
    env = WipeEnv(episode_length=episode_length, arc_fraction=arc_fraction)
    rows, paths = [], []
    for k in range(n_rollouts):
        path, metrics = rollout(env, policy, pre, post, ROLLOUT_SEED0 + k)
        rows.append(metrics)
        paths.append(np.round(path, 5).tolist())
    env.close()
    return {"rollouts": rows, "paths": paths}


def main(argv: list[str] | None = None) -> int:
    """``python -m recipes.franka_wipe.evaluate PRETRAINED N_ROLLOUTS EPISODE_LENGTH OUT_JSON [ARC]``."""
    import json
    import sys

    args = sys.argv[1:] if argv is None else argv
    if len(args) not in (4, 5):
        raise SystemExit(
            "usage: python -m recipes.franka_wipe.evaluate PRETRAINED N_ROLLOUTS EPISODE_LENGTH OUT_JSON "
            "[ARC_FRACTION (default 0.9)]"
        )
    arc = float(args[4]) if len(args) == 5 else 0.9
    result = evaluate_checkpoint(Path(args[0]), int(args[1]), int(args[2]), arc)
    Path(args[3]).write_text(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
