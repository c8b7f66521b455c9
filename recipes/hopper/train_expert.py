"""Train the Hopper-v4 expert with stable-baselines3 (paper Sec. 4: locomotion experiment).

The paper trains its expert with PPO; on this 2-core CPU box PPO plateaued near return 1000 after 1M steps,
so the default here is SAC with RL-zoo Hopper hyperparameters (see docs/results/hopper.md). The best
checkpoint found by the periodic evaluation is kept, re-evaluated over 10 episodes, and recorded in a JSON
next to it.

    python -m recipes.hopper.train_expert --algo sac --steps 300000 --seed 0 --out recipes/hopper/expert
"""

from __future__ import annotations

import argparse
import json
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import cast

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.utils import set_random_seed

ENV_ID = "Hopper-v4"
ALGOS: dict[str, type[BaseAlgorithm]] = {"sac": SAC, "td3": TD3, "ppo": PPO}


def make_model(algo: str, env: gym.Env, seed: int) -> SAC | TD3 | PPO:
    """Build the learner with RL-zoo style Hopper hyperparameters."""
    if algo == "sac":
        return SAC("MlpPolicy", env, learning_starts=10_000, seed=seed, device="cpu", verbose=0)
    if algo == "td3":
        if not isinstance(env.action_space, gym.spaces.Box):
            raise TypeError(f"TD3 needs a continuous (Box) action space, not {env.action_space}")
        n_act = env.action_space.shape[0]
        noise = NormalActionNoise(np.zeros(n_act), 0.1 * np.ones(n_act))
        return TD3(
            "MlpPolicy",
            env,
            learning_rate=1e-3,
            learning_starts=10_000,
            batch_size=256,
            action_noise=noise,
            policy_kwargs={"net_arch": [400, 300]},
            seed=seed,
            device="cpu",
            verbose=0,
        )
    if algo == "ppo":
        return PPO(
            "MlpPolicy",
            env,
            n_steps=512,
            batch_size=32,
            gamma=0.999,
            learning_rate=9.8e-5,
            ent_coef=0.0023,
            clip_range=0.2,
            n_epochs=5,
            gae_lambda=0.99,
            max_grad_norm=0.7,
            vf_coef=0.835,
            seed=seed,
            device="cpu",
            verbose=0,
        )
    raise ValueError(f"unknown algo {algo!r}: use one of {sorted(ALGOS)}")


class ProgressLog(BaseCallback):
    """Print steps, throughput and the mean of recent training episode returns every `every` steps."""

    def __init__(self, every: int) -> None:
        super().__init__()
        self.every = every
        self.t0 = time.time()

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every == 0:
            ep = [e["r"] for e in self.model.ep_info_buffer] if self.model.ep_info_buffer else [float("nan")]
            dt = time.time() - self.t0
            print(
                f"[train] steps={self.num_timesteps} fps={self.num_timesteps / dt:.0f} "
                f"ep_return(last {len(ep)})={np.mean(ep):.0f} wall={dt / 60:.1f}min",
                flush=True,
            )
        return True


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algo", choices=sorted(ALGOS), default="sac")
    p.add_argument("--steps", type=int, default=300_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-every", type=int, default=10_000)
    p.add_argument("--eval-episodes", type=int, default=5)
    p.add_argument("--out", type=Path, default=Path("recipes/hopper/expert"))
    p.add_argument("--work", type=Path, default=Path("outputs/hopper_expert"), help="checkpoints go here")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument(
        "--finalize-from",
        type=Path,
        default=None,
        help="skip training: evaluate this checkpoint (e.g. the best one of a run stopped early) and save it",
    )
    p.add_argument(
        "--resume-from",
        type=Path,
        default=None,
        help="continue training this checkpoint for --steps more steps (fresh replay buffer, short warm-up)",
    )
    p.add_argument(
        "--trained-steps",
        type=int,
        default=None,
        help="with --finalize-from/--resume-from: the checkpoint's training steps so far",
    )
    p.add_argument(
        "--training-command", default=None, help="with --finalize-from: the run's training command"
    )
    args = p.parse_args(argv)
    if args.finalize_from is not None:
        model = ALGOS[args.algo].load(args.finalize_from, device="cpu")
        steps = args.trained_steps if args.trained_steps is not None else args.steps
        finalize(model, args, argv, steps=steps, wall=None, best_during=None)
        return

    torch.set_num_threads(args.threads)
    set_random_seed(args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    env = gym.make(ENV_ID)
    env.reset(seed=args.seed)
    eval_env = gym.make(ENV_ID)
    eval_env.reset(seed=args.seed + 1000)
    prior = 0
    if args.resume_from is not None:
        # The replay buffer is not saved with a checkpoint: refill it from the loaded policy
        # (1k steps) instead of 10k uniform-random steps before updates resume.
        model = ALGOS[args.algo].load(args.resume_from, env=env, device="cpu", learning_starts=1_000)
        model.set_random_seed(args.seed)
        prior = args.trained_steps or 0
    else:
        model = make_model(args.algo, env, args.seed)
    ckpt_dir = args.work / f"{args.algo}_seed{args.seed}"
    evalcb = EvalCallback(
        eval_env,
        n_eval_episodes=args.eval_episodes,
        eval_freq=args.eval_every,
        best_model_save_path=str(ckpt_dir),
        deterministic=True,
        verbose=1,
    )
    t0 = time.time()
    model.learn(total_timesteps=args.steps, callback=[evalcb, ProgressLog(args.eval_every)])
    wall = time.time() - t0

    best_path = ckpt_dir / "best_model.zip"
    best = ALGOS[args.algo].load(best_path, device="cpu") if best_path.exists() else model
    finalize(
        best, args, argv, steps=prior + args.steps, wall=wall, best_during=float(evalcb.best_mean_reward)
    )


def finalize(
    best,
    args: argparse.Namespace,
    argv: list[str] | None,
    *,
    steps: int,
    wall: float | None,
    best_during: float | None,
):
    """Evaluate `best` over 10 fresh episodes, save it as expert.zip and write expert.json beside it."""
    args.out.mkdir(parents=True, exist_ok=True)
    final_env = gym.make(ENV_ID)
    final_env.reset(seed=args.seed + 2000)
    # cast: SB3 types the result as the union of both modes; return_episode_rewards=True gives the lists
    rets, lens = cast(
        tuple[list[float], list[int]],
        evaluate_policy(best, final_env, n_eval_episodes=10, deterministic=True, return_episode_rewards=True),
    )
    out_zip = args.out / "expert.zip"
    best.save(out_zip, exclude=["replay_buffer", "rollout_buffer"])
    record = {
        "env": ENV_ID,
        "algo": args.algo,
        "command": "python -m recipes.hopper.train_expert "
        + shlex.join(argv if argv is not None else sys.argv[1:]),
        "training_command": args.training_command,
        "seed": args.seed,
        "steps": steps,
        "best_eval_mean_return_during_training": best_during,
        "wall_time_s": None if wall is None else round(wall, 1),
        "eval_episodes": 10,
        "eval_seed": args.seed + 2000,
        "mean_return": float(np.mean(rets)),
        "std_return": float(np.std(rets)),
        "returns": [float(r) for r in rets],
        "episode_lengths": [int(n) for n in lens],
        "machine": f"{platform.machine()} {platform.processor() or ''} {torch.get_num_threads()} torch "
        "thread(s)",
        "versions": {
            "stable_baselines3": __import__("stable_baselines3").__version__,
            "gymnasium": gym.__version__,
        },
    }
    (args.out / "expert.json").write_text(json.dumps(record, indent=2) + "\n")
    print(
        f"[done] mean return {record['mean_return']:.1f} +- {record['std_return']:.1f} -> {out_zip}",
        flush=True,
    )


if __name__ == "__main__":
    main()
