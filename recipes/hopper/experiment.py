"""The Hopper-v4 experiment of the paper (Sec. 4, Table 1), end to end.

Stages (each cached under --work and reused while its inputs hold, `recipes.stages`: an interrupted run
resumes where it stopped, and a changed input redoes exactly the stages that depend on it):
  1. demos:    imperfect expert rollouts as a LeRobot dataset (`demos.py`)
  2. curate:   `pacer-curate DEMOS CURATED` (adds pacer.phase / pacer.weight / pacer.action)
  3. train:    `lerobot-train --policy.type=<method>` for every method x seed, same data and budget
  4. evaluate: episodic return in the clean and perturbed settings of the `pacer_hopper` env plugin
  5. report:   table + claim check + detection quality -> docs/results/hopper.md and a PNG figure
"""

from __future__ import annotations

import json
import math
import os
import shlex
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

from recipes import stages
from recipes.machine import describe_machine
from recipes.stages import Stage

from .expert import EXPERT_DIR, expert_record

BASELINES = ("pacer_bc", "pacer_wbc", "pacer_bcrnn", "pacer_ileed")  # train on the raw `action`
# The PACER rows: each curates the demos with its own `pacer-curate` options into its own dataset and
# trains `--policy.type=pacer` there. "pacer" is the paper's math (`Plan.curate_args`); the baselines
# read its dataset.
PACER_ROWS: dict[str, tuple[str, ...] | None] = {
    "pacer": None,  # Plan.curate_args (default `--preset paper`; `--curate-args` overrides it)
    "pacer_default": (),  # the project's default; on Hopper `--phase-method auto` picks the cyclic phase
    "pacer_paper_cyclic": ("--preset", "paper", "--phase-method", "cyclic"),  # the paper's math, cyclic phase
}
METHODS = (*BASELINES, *PACER_ROWS)
SETTINGS = ("clean", "perturbed")
REPO_ID = "pacer/hopper_demos"
EVAL_SEED_BASE = 100_000  # evaluation episodes never reuse a demo's reset seed
BIN = Path(sys.executable).parent
LIBRARIES = ("lerobot", "torch", "numpy", "gymnasium", "mujoco")
"""Distributions whose versions are part of every stage's inputs (they simulate, write, train, roll out)."""
ENV_CODE = "recipes/envs/lerobot_env_pacer_hopper"


@dataclass
class Plan:
    """Sizes of one run of the experiment; the defaults are the full protocol."""

    n_demos: int = 10
    episode_length: int = 1000
    demo_seed: int = 0
    methods: tuple[str, ...] = METHODS
    seeds: tuple[int, ...] = (0, 1, 2)
    episodes: int = 10
    epochs: float = 240.0
    batch_size: int = 256
    steps: int | None = None  # overrides epochs: the same number of optimiser steps for every method
    expert: bool = True  # False: random actions stand in for the expert (smoke runs only)
    eval_backend: str = "inprocess"  # or "lerobot-eval"
    train_backend: str = (
        "lerobot-train"  # or "inprocess": lerobot-train's own `train()`, one process for all runs
    )
    extra_train_args: dict[str, list[str]] = field(default_factory=dict)
    jobs: int = 1  # trainings run at the same time (lerobot-train backend only)
    # `pacer-curate` options: the paper's math (the row docs/results/hopper.md reports as "PACER")
    curate_args: tuple[str, ...] = ("--preset", "paper")

    rnn_batch_size: int = 64  # BC-RNN: batch of windows (Table 3)
    rnn_stride: int = 16  # BC-RNN: windows per epoch = frames / stride (Table 3: sequence 32, stride 16)

    def batch(self, method: str) -> int:
        return self.rnn_batch_size if method == "pacer_bcrnn" else self.batch_size

    def train_steps(self, method: str, n_frames: int) -> int:
        """Optimiser steps for `epochs` passes over the data (Appendix B: 240 epochs).

        An epoch is `n_frames` samples for the per-frame methods and `n_frames / rnn_stride` windows for
        BC-RNN (the paper's stride-16 windows). `steps` overrides this with one number for every method.
        """
        if self.steps is not None:
            return self.steps
        samples = n_frames / self.rnn_stride if method == "pacer_bcrnn" else n_frames
        return max(1, math.ceil(self.epochs * samples / self.batch(method)))


def smoke_plan() -> Plan:
    """Tiny sizes for CI: 2 short demos, 2 train steps, 1 seed x 1 short episode per setting."""
    return Plan(
        n_demos=2,
        episode_length=40,
        seeds=(0,),
        episodes=1,
        steps=2,
        batch_size=16,
        expert=(EXPERT_DIR / "expert.zip").exists(),
    )


class Runner:
    """Runs the stages of one `Plan` in `work`, logging every command and stage wall time."""

    def __init__(self, plan: Plan, work: Path, *, verbose: bool = True) -> None:
        self.plan = plan
        self.work = Path(work)
        self.verbose = verbose
        self.commands: list[str] = []
        self.timings: dict[str, float] = {}
        self.env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1", "WANDB_MODE": "offline"}

    # -- helpers ---------------------------------------------------------------------------------------
    def log(self, msg: str) -> None:
        if self.verbose:
            print(f"[hopper] {msg}", flush=True)

    def run(self, cmd: list[str], log_file: Path) -> None:
        """Run a subprocess, keep its output in `log_file`, fail with the log's tail."""
        self.commands.append(shlex.join(cmd))
        log_file.parent.mkdir(parents=True, exist_ok=True)
        with log_file.open("w") as fh:
            proc = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT, env=self.env, check=False)
        if proc.returncode != 0:
            tail = log_file.read_text()[-3000:]
            raise RuntimeError(
                f"command failed ({proc.returncode}): {shlex.join(cmd)}\n--- {log_file} ---\n{tail}"
            )

    def timed(self, name: str, fn, *args):
        t0 = time.time()
        out = fn(*args)
        self.timings[name] = self.timings.get(name, 0.0) + time.time() - t0
        return out

    @property
    def demos_dir(self) -> Path:
        return self.work / "demos"

    @property
    def curated_dir(self) -> Path:
        return self.work / "curated"

    def curated_for(self, method: str) -> Path:
        """The dataset `method` trains on: the extra PACER rows have their own, the rest share `curated`."""
        own = method in PACER_ROWS and method != "pacer"
        return self.work / f"curated_{method}" if own else self.curated_dir

    def curate_options(self, method: str) -> tuple[str, ...]:
        options = PACER_ROWS[method]
        return self.plan.curate_args if options is None else options

    def run_dir(self, method: str, seed: int) -> Path:
        return self.work / "train" / f"{method}_seed{seed}"

    def checkpoint(self, method: str, seed: int) -> Path:
        return self.run_dir(method, seed) / "checkpoints" / "last" / "pretrained_model"

    # -- stages ----------------------------------------------------------------------------------------
    def demos_stage(self) -> Stage:
        p = self.plan
        return Stage.with_versions(
            self.demos_dir,
            LIBRARIES,
            n_demos=p.n_demos,
            seed=p.demo_seed,
            episode_length=p.episode_length,
            expert=stages.tree_digest(EXPERT_DIR) if p.expert else None,
            code=stages.source_digest("recipes/hopper/demos.py", "recipes/hopper/expert.py", ENV_CODE),
        )

    def curate_stage(self, method: str) -> Stage:
        return Stage.with_versions(
            self.curated_for(method),
            LIBRARIES,
            options=list(self.curate_options(method)),
            demos=stages.dataset_digest(self.demos_dir),
            code=stages.source_digest("pacer_curate"),
        )

    def train_stage(self, method: str, seed: int, args: list[str]) -> Stage:
        return Stage.with_versions(
            self.run_dir(method, seed),
            LIBRARIES,
            command=stages.portable(args, work=self.work),
            data=stages.dataset_digest(self.curated_for(method)),
            code=stages.source_digest("policies"),
        )

    def eval_stage(self, method: str, seed: int, setting: str, out: Path) -> Stage:
        p = self.plan
        return Stage.with_versions(
            out,
            LIBRARIES,
            setting=setting,
            episodes=p.episodes,
            start=EVAL_SEED_BASE + 1000 * seed,
            episode_length=p.episode_length,
            backend=p.eval_backend,
            model=stages.checkpoint_digest(self.checkpoint(method, seed)),
            code=stages.source_digest("recipes/hopper/evaluate.py", ENV_CODE, "policies"),
        )

    # -- stages ----------------------------------------------------------------------------------------
    def demos(self) -> dict:
        summary_file = self.work / "demos.json"
        stage = self.demos_stage()
        if stage.reusable(self.log) and summary_file.exists():
            return json.loads(summary_file.read_text())
        from .demos import make_demos, summarise

        stage.clear()
        p = self.plan
        self.log(f"demos: {p.n_demos} rollouts ({'expert' if p.expert else 'random actions'})")
        demos = make_demos(
            self.demos_dir, p.n_demos, p.demo_seed, EXPERT_DIR if p.expert else None, p.episode_length
        )
        summary = summarise(demos)
        self.commands.append(
            f"python -m recipes.hopper.demos {self.demos_dir} --n-demos {p.n_demos} --seed {p.demo_seed} "
            f"--episode-length {p.episode_length}" + ("" if p.expert else " --random-expert")
        )
        summary_file.write_text(json.dumps(summary, indent=2) + "\n")
        stage.done()
        return summary

    def curate(self) -> dict:
        """`pacer-curate` once per PACER row (the paper's row always: the baselines train on its dataset).

        Returns {row: detection metrics (w < 0.5 against the ground-truth perturbation mask, from the run
        record) + the phase method and its quality verdict}.
        """
        from pacer_curate.curation import CurationReport

        rows = ["pacer", *(m for m in self.plan.methods if m in PACER_ROWS and m != "pacer")]
        out = {}
        for method in rows:
            curated = self.curated_for(method)
            stage = self.curate_stage(method)
            if not stage.reusable(self.log):
                exe = BIN / "pacer-curate"
                if not exe.exists():
                    raise RuntimeError(f"{exe} not found: install the project with `make install`")
                self.log(f"curate: pacer-curate {shlex.join(self.curate_options(method))}")
                cmd = [str(exe), str(self.demos_dir), str(curated), "--quiet", *self.curate_options(method)]
                self.run(cmd, self.work / f"logs/curate_{method}.log")
                stage.done()
            # the run record already holds the trust's detection metrics against `ground_truth.corrupted`
            record = CurationReport.read(curated)
            if record.detection is None:
                raise RuntimeError(f"{curated}: no ground_truth.corrupted column to score the trust against")
            out[method] = {**record.detection, "phase": record.phase_choice}
        return out

    def train(self, n_frames: int) -> dict:
        """`lerobot-train` every method x seed; with `jobs` > 1 several run at once."""
        p = self.plan
        if p.jobs > 1 and p.train_backend == "inprocess":
            raise ValueError("--jobs > 1 needs --train-backend lerobot-train (one process per training)")
        budget = {m: {"steps": p.train_steps(m, n_frames), "batch_size": p.batch(m)} for m in p.methods}
        # seed by seed, so a run cut short can be resumed or reported with the seeds it finished (--seeds)
        todo = []
        for s in p.seeds:
            for m in p.methods:
                args = self.train_args(m, s, **budget[m])
                stage = self.train_stage(m, s, args)
                if not stage.reusable(self.log):
                    todo.append((m, s, args, stage))
        with ThreadPoolExecutor(max_workers=max(1, p.jobs)) as pool:
            for fut in [pool.submit(self.train_one, m, s, a, stage, **budget[m]) for m, s, a, stage in todo]:
                fut.result()
        return budget

    def train_args(self, method: str, seed: int, *, steps: int, batch_size: int) -> list[str]:
        """The `lerobot-train` arguments of one (method, seed)."""
        return [
            f"--dataset.repo_id={REPO_ID}_pacer",
            f"--dataset.root={self.curated_for(method)}",
            f"--policy.type={'pacer' if method in PACER_ROWS else method}",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            f"--batch_size={batch_size}",
            f"--steps={steps}",
            f"--save_freq={steps}",
            f"--log_freq={max(1, steps // 10)}",
            "--num_workers=0",
            f"--seed={seed}",
            "--wandb.enable=false",
            f"--output_dir={self.run_dir(method, seed)}",
            *(["--policy.warmup_steps=" + str(max(1, steps // 3))] if method == "pacer_ileed" else []),
            *self.plan.extra_train_args.get(method, []),
        ]

    def train_one(
        self, method: str, seed: int, args: list[str], stage: Stage, *, steps: int, batch_size: int
    ) -> None:
        """Run one training with ``args`` (:meth:`train_args`) and record its ``stage``."""
        p = self.plan
        stage.clear()
        self.log(f"train: {method} seed {seed} ({steps} steps, batch {batch_size})")
        if p.train_backend == "inprocess":
            self.commands.append(shlex.join(["lerobot-train", *args]))
            self.timed(f"train {method}", train_inprocess, args)
        else:
            log = self.work / "logs" / f"train_{method}_seed{seed}.log"
            self.timed(f"train {method}", self.run, [str(BIN / "lerobot-train"), *args], log)
        stage.done()

    def evaluate(self) -> dict:
        """Per-episode returns, keyed [method][setting][seed]."""
        from .evaluate import evaluate_inprocess, lerobot_eval_command, read_lerobot_eval

        p = self.plan
        results: dict = {}
        for method in p.methods:
            for setting in SETTINGS:
                for seed in p.seeds:
                    out = self.work / "eval" / f"{method}_seed{seed}_{setting}.json"
                    stage = self.eval_stage(method, seed, setting, out)
                    if not stage.reusable(self.log):
                        start = EVAL_SEED_BASE + 1000 * seed
                        ckpt = self.checkpoint(method, seed)
                        self.log(f"eval: {method} seed {seed} {setting}")
                        if p.eval_backend == "lerobot-eval":
                            eval_dir = self.work / "eval" / f"{method}_seed{seed}_{setting}"
                            cmd = lerobot_eval_command(
                                ckpt, setting, p.episodes, start, p.episode_length, eval_dir
                            )
                            self.timed("evaluate", self.run, cmd, self.work / "logs" / f"{eval_dir.name}.log")
                            rets = read_lerobot_eval(eval_dir)
                        else:
                            rets = self.timed(
                                "evaluate",
                                evaluate_inprocess,
                                ckpt,
                                setting,
                                p.episodes,
                                start,
                                p.episode_length,
                            )
                        out.parent.mkdir(parents=True, exist_ok=True)
                        out.write_text(json.dumps({"returns": rets, "start_seed": start}) + "\n")
                        stage.done()
                    rets = json.loads(out.read_text())["returns"]
                    results.setdefault(method, {}).setdefault(setting, {})[seed] = rets
        return results

    def run_all(self) -> dict:
        t0 = time.time()
        self.work.mkdir(parents=True, exist_ok=True)
        demos = self.timed("demos", self.demos)
        pacer_rows = self.timed("curate", self.curate)
        budget = self.train(demos["n_frames"])
        returns = self.evaluate()
        self.timings["total"] = time.time() - t0
        return {
            "plan": asdict(self.plan),
            "demos": demos,
            "detection": {k: v for k, v in pacer_rows["pacer"].items() if k != "phase"},  # the paper row's
            "pacer_rows": pacer_rows,
            "budget": budget,
            "returns": returns,
            "timings": self.timings,
            "commands": self.commands,
            "machine": describe_machine(),
            "expert": expert_record() if self.plan.expert else None,
        }


def train_inprocess(args: list[str]) -> None:
    """What `lerobot-train ARGS` runs (`lerobot.scripts.lerobot_train.train`), without a new process."""
    import draccus
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.scripts.lerobot_train import train
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()
    train(draccus.parse(config_class=TrainPipelineConfig, args=args))
