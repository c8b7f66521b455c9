"""Episodic return of a trained checkpoint in the `pacer_hopper` env (clean or perturbed setting).

`evaluate_inprocess` runs the rollout code of `lerobot-eval` (`lerobot.scripts.lerobot_eval.eval_policy`) on
the env plugin's vector env, with the policy and processors built exactly as `lerobot-eval` builds them, but
in one process and without rendering videos (on a 2-core CPU the per-call start-up and the 10 rendered
episodes of `lerobot-eval` cost more than the rollouts). `lerobot_eval_command` gives the equivalent
`lerobot-eval` call.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def env_config(setting: str, episode_length: int = 1000):
    from lerobot_env_pacer_hopper import PacerHopperEnvConfig

    return PacerHopperEnvConfig(setting=setting, episode_length=episode_length)


def evaluate_inprocess(
    checkpoint: Path, setting: str, n_episodes: int, start_seed: int, episode_length: int = 1000
) -> list[float]:
    """Returns of `n_episodes` episodes with reset seeds start_seed, start_seed + 1, ..."""
    import torch
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.envs.factory import make_env, make_env_pre_post_processors
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.scripts.lerobot_eval import eval_policy
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()
    env_cfg = env_config(setting, episode_length)
    envs = make_env(env_cfg, n_envs=n_episodes)
    vec = envs[env_cfg.type][0]
    policy_cfg = PreTrainedConfig.from_pretrained(checkpoint)
    policy_cfg.pretrained_path = checkpoint
    policy_cfg.device = "cpu"
    policy = make_policy(cfg=policy_cfg, env_cfg=env_cfg)
    policy.eval()
    pre, post = make_pre_post_processors(
        policy_cfg=policy_cfg,
        pretrained_path=str(checkpoint),
        preprocessor_overrides={"device_processor": {"device": "cpu"}},
    )
    env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy_cfg)
    try:
        with torch.no_grad():
            info = eval_policy(
                vec,
                policy,
                env_pre,
                env_post,
                pre,
                post,
                n_episodes=n_episodes,
                start_seed=start_seed,
            )
    finally:
        vec.close()
    return [float(ep["sum_reward"]) for ep in info["per_episode"]]


def lerobot_eval_command(
    checkpoint: Path, setting: str, n_episodes: int, start_seed: int, episode_length: int, out: Path
) -> list[str]:
    """The `lerobot-eval` call that evaluates the same episodes (and renders 10 of them to video)."""
    return [
        str(Path(sys.executable).parent / "lerobot-eval"),
        f"--policy.path={checkpoint}",
        "--policy.device=cpu",
        "--env.type=pacer_hopper",
        f"--env.setting={setting}",
        f"--env.episode_length={episode_length}",
        f"--eval.n_episodes={n_episodes}",
        f"--eval.batch_size={n_episodes}",
        "--eval.use_async_envs=false",
        f"--seed={start_seed}",
        f"--output_dir={out}",
    ]


def read_lerobot_eval(out: Path) -> list[float]:
    """Per-episode returns from `lerobot-eval`'s eval_info.json."""
    info = json.loads((Path(out) / "eval_info.json").read_text())
    return [float(r) for task in info["per_task"] for r in task["metrics"]["sum_rewards"]]
