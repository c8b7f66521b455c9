"""Imperfect Hopper-v4 demonstrations (paper Sec. 4): expert rollouts with injected operator slip-ups.

Each demonstration is one expert rollout in `PacerHopperEnv` with the demo perturbation process switched on:
short segments of biased action offsets start at random times (`PerturbationSpec`). The *executed*
(perturbed) actions are recorded as `action`, like an operator's slip-up would be, and
`ground_truth.corrupted` is 1.0 exactly on the perturbed frames. Rollouts that fall (early termination) are
kept: they have not completed the task.

    python -m recipes.hopper.demos OUT --n-demos 10 --seed 0
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from lerobot_env_pacer_hopper import PacerHopperEnv, PerturbationSpec

from .expert import EXPERT_DIR, Policy, load_expert, random_policy

DEMO_PERTURBATION = PerturbationSpec(rate=5.0, min_len=10, max_len=25, magnitude=(0.5, 1.0), max_joints=2)
STATE_NAMES = ["z", "angle", "thigh", "leg", "foot", "vx", "vz", "vangle", "vthigh", "vleg", "vfoot"]
ACTION_NAMES = ["thigh", "leg", "foot"]
FEATURES = {
    "observation.state": {"dtype": "float32", "shape": (11,), "names": STATE_NAMES},
    "action": {"dtype": "float32", "shape": (3,), "names": ACTION_NAMES},
    "ground_truth.corrupted": {"dtype": "float32", "shape": (1,), "names": None},
}


@dataclass
class Demo:
    state: np.ndarray  # (T, 11) observation before each step
    action: np.ndarray  # (T, 3) executed action
    expert_action: np.ndarray  # (T, 3) what the expert commanded
    corrupted: np.ndarray  # (T,) bool, True on perturbed frames
    ret: float
    terminated: bool  # fell before the time limit


def rollout_demo(
    policy: Policy, seed: int, spec: PerturbationSpec = DEMO_PERTURBATION, episode_length: int = 1000
) -> Demo:
    """One perturbed expert rollout; the episode's perturbation schedule is a function of `seed`."""
    env = PacerHopperEnv(episode_length=episode_length, perturbation=spec, render_mode=None)
    obs, _ = env.reset(seed=seed)
    states, actions, commanded, flags, ret = [], [], [], [], 0.0
    terminated = truncated = False
    while not (terminated or truncated):
        a = np.asarray(policy(obs["agent_pos"]), dtype=np.float64)
        states.append(obs["agent_pos"])
        commanded.append(np.clip(a, -1.0, 1.0))
        obs, r, terminated, truncated, info = env.step(a)
        actions.append(info["executed_action"])
        flags.append(info["perturbed"])
        ret += r
    env.close()
    return Demo(
        state=np.asarray(states, dtype=np.float32),
        action=np.asarray(actions, dtype=np.float32),
        expert_action=np.asarray(commanded, dtype=np.float32),
        corrupted=np.asarray(flags, dtype=bool),
        ret=ret,
        terminated=bool(terminated),
    )


def write_dataset(demos: list[Demo], root: Path, repo_id: str = "pacer/hopper_demos", fps: int = 125) -> None:
    """Write the demos as a LeRobot v3.0 dataset at `root` (must not exist)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset.create(repo_id=repo_id, fps=fps, features=FEATURES, root=root, use_videos=False)
    for d in demos:
        for t in range(len(d.action)):
            ds.add_frame(
                {
                    "observation.state": d.state[t],
                    "action": d.action[t],
                    "ground_truth.corrupted": np.array([float(d.corrupted[t])], dtype=np.float32),
                    "task": "hop forward",
                }
            )
        ds.save_episode()
    ds.finalize()


def make_demos(
    root: Path,
    n_demos: int,
    seed: int,
    expert_dir: Path | None = EXPERT_DIR,
    episode_length: int = 1000,
    spec: PerturbationSpec = DEMO_PERTURBATION,
) -> list[Demo]:
    """Roll out and write `n_demos` demos (seeds seed..seed+n-1); expert_dir=None: random actions."""
    policy = load_expert(expert_dir) if expert_dir is not None else random_policy(seed)
    demos = [rollout_demo(policy, seed + i, spec, episode_length) for i in range(n_demos)]
    write_dataset(demos, Path(root))
    return demos


def summarise(demos: list[Demo]) -> dict:
    """Counts for the results doc."""
    lengths = [len(d.action) for d in demos]
    return {
        "n_demos": len(demos),
        "n_frames": int(sum(lengths)),
        "lengths": lengths,
        "returns": [round(d.ret, 1) for d in demos],
        "n_terminated_early": int(sum(d.terminated for d in demos)),
        "corrupted_fraction": float(np.mean(np.concatenate([d.corrupted for d in demos]))),
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description="Write imperfect Hopper-v4 demonstrations as a LeRobot dataset.")
    p.add_argument("out", type=Path)
    p.add_argument("--n-demos", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episode-length", type=int, default=1000)
    p.add_argument(
        "--random-expert", action="store_true", help="random actions instead of the expert (smoke)"
    )
    args = p.parse_args(argv)
    demos = make_demos(
        args.out, args.n_demos, args.seed, None if args.random_expert else EXPERT_DIR, args.episode_length
    )
    print(summarise(demos))


if __name__ == "__main__":
    main()
