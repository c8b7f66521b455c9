"""The Franka wiping experiment of the paper's Table 2: demos -> pacer-curate -> lerobot-train -> rollouts.

Two sets of demonstrations come from the same generator, perturbations and seeds: the open arc (0.9 of the
circle, the main table and the ablations) and the full circle (start = end, the paper's Fig. 1; the rows
``..., full circle``), each with its own curations and its own env for the rollouts (``arc_fraction``).
Every stage writes its outputs under ``out`` and is skipped when they exist and were made from the
same inputs (:mod:`recipes.stages`: the demo options, the bytes of the dataset a curation or training
read, the checkpoint an evaluation loads, the code of each), so an interrupted run resumes where it
stopped and a changed input redoes exactly the stages that depend on it. Training runs ``lerobot-train``
(Appendix B settings, same data and epochs for every method); evaluation runs in-process
(:mod:`recipes.franka_wipe.evaluate`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import stages
from .demos import DemoConfig, generate_demos, write_dataset

BIN = Path(sys.executable).parent
OPEN_ARC, FULL_CIRCLE_ARC = 0.9, 1.0
"""``arc_fraction`` of the demos and the rollout env: the open arc (main table) and the full circle."""


@dataclass(frozen=True)
class Method:
    """One row of the results table: a policy type trained on one curation, with extra policy flags."""

    name: str
    policy_type: str
    curation: str = "default"
    policy_args: tuple[str, ...] = ()
    full_circle: bool = False
    """Trained on the full-circle demonstrations and rolled out in the full-circle env."""

    @property
    def slug(self) -> str:
        return "".join(c if c.isalnum() else "_" for c in self.name.lower()).strip("_")

    @property
    def arc_fraction(self) -> float:
        return FULL_CIRCLE_ARC if self.full_circle else OPEN_ARC


METHODS = (
    Method("BC", "pacer_bc"),
    Method("Weighted-BC", "pacer_wbc"),
    Method("BC-RNN", "pacer_bcrnn"),
    Method("ILEED", "pacer_ileed"),
    Method("PACER (paper)", "pacer", "paper"),
    Method("PACER (default)", "pacer", "default"),
)
ABLATIONS = (  # ablations of the paper's method (on top of --preset paper)
    Method("PACER, phase = time", "pacer", "time"),
    Method(
        "PACER, weights only (raw targets)",
        "pacer",
        "paper",
        policy_args=("--policy.use_repaired_targets=false",),
    ),
    Method(
        "PACER, repair only (unit weights)", "pacer", "paper", policy_args=("--policy.use_weights=false",)
    ),
    Method("PACER, centred z", "pacer", "centred"),
    Method("PACER, without leave-one-out", "pacer", "no_loo"),
)
FULL_CIRCLE = (  # the same training and evaluation on the full-circle demonstrations (issue #16)
    Method("BC, full circle", "pacer_bc", full_circle=True),
    Method("PACER (default), full circle", "pacer", "default", full_circle=True),
    Method("PACER (paper), full circle", "pacer", "paper", full_circle=True),
)
VARIANTS = (  # run only when named in --methods, beside the default's rows
    Method("PACER (--no-repair-detrend)", "pacer", "consensus_repair"),
    Method("PACER (--no-repair-detrend), full circle", "pacer", "consensus_repair", full_circle=True),
)
"""Curations beside the default for a paired check: ``--no-repair-detrend``, the default from 2026-12-17 to
2026-12-24 (its repair against the consensus alone; docs/method.md, "Demos that differ on purpose")."""
CURATIONS = {
    "default": (),
    "consensus_repair": ("--no-repair-detrend",),
    "paper": ("--preset", "paper"),
    "time": ("--preset", "paper", "--phase-method", "time"),
    "centred": ("--preset", "paper", "--z-score", "centred"),
    "no_loo": ("--preset", "paper", "--no-leave-one-out"),
}
"""pacer-curate options of each curation (all on the same raw demonstrations): ``default`` is the project's
default (plain ``pacer-curate IN OUT``: the state-conditioned, temporally pooled consensus, not in the paper,
docs/method.md; the baselines read their raw actions from it too), ``paper`` the paper's math
(``--preset paper``), the others the ablations on top of ``--preset paper``."""

MLP_BATCH = 8192  # Table 3, shared by BC / PACER / Weighted-BC / ILEED
RNN_BATCH, RNN_SEQ, RNN_STRIDE = 64, 32, 16  # Table 3, BC-RNN


@dataclass
class RunConfig:
    out: Path = Path("outputs/franka_wipe")
    demos: DemoConfig = field(default_factory=DemoConfig)
    seeds: tuple[int, ...] = (0, 1, 2)
    ablation_seeds: tuple[int, ...] = (0, 1, 2)
    epochs: int = 240
    n_rollouts: int = 10
    episode_length: int = 300
    methods: tuple[Method, ...] = METHODS
    ablations: tuple[Method, ...] = ABLATIONS
    full_circle: tuple[Method, ...] = FULL_CIRCLE
    full_circle_seeds: tuple[int, ...] = (0, 1, 2)
    curate_seed: int = 0
    jobs: int = 1
    """(method, seed) runs trained at the same time (each lerobot-train is mostly single-threaded)."""
    log: bool = True

    def say(self, message: str) -> None:
        if self.log:
            print(f"[franka_wipe {time.strftime('%H:%M:%S')}] {message}", flush=True)

    def data_dir(self, full_circle: bool = False) -> Path:
        """Raw demos (``raw``) and curations (``curated_KEY``) of the open arc or of the full circle."""
        return self.out / ("data_full_circle" if full_circle else "data")

    def demo_config(self, full_circle: bool = False) -> DemoConfig:
        """The demo generator's options: the full circle changes only ``arc_fraction``."""
        return dataclasses.replace(self.demos, arc_fraction=FULL_CIRCLE_ARC) if full_circle else self.demos


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.update({"HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1", "WANDB_MODE": "offline"})
    return env


def _run(cmd: list[str], log_path: Path) -> None:
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with log_path.open("w") as log:
        proc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, env=_env(), check=False)
    if proc.returncode != 0:
        tail = log_path.read_text().strip().splitlines()[-5:]
        raise RuntimeError(
            f"command failed ({proc.returncode}): {' '.join(cmd)}\n  log {log_path}:\n" + "\n".join(tail)
        )


def read_columns(root: Path, names: list[str]) -> dict[str, np.ndarray]:
    """Columns of a LeRobot dataset, in index order ((1,)-shaped features flattened), read by dataset_io."""
    from pacer_curate.dataset_io import read_dataset
    from pacer_curate.schema import column_to_numpy

    src = read_dataset(root)
    order = np.argsort(src.column_numpy("index"), kind="stable")
    result = {}
    for n in names:
        arr = column_to_numpy(src.table.column(n), n)
        result[n] = (arr[:, 0] if arr.shape[1] == 1 else arr)[order]
    return result


def train_steps(method: Method, episode_lengths: list[int], epochs: int) -> tuple[int, int]:
    """(batch size, steps) of ``epochs`` passes over the data at the Table 3 batch size."""
    if method.policy_type == "pacer_bcrnn":
        windows = sum(max(1, (t - RNN_SEQ) // RNN_STRIDE + 1) for t in episode_lengths)
        return RNN_BATCH, epochs * math.ceil(windows / RNN_BATCH)
    return MLP_BATCH, epochs * math.ceil(sum(episode_lengths) / MLP_BATCH)


def train_command(method: Method, data: Path, out: Path, seed: int, batch: int, steps: int) -> list[str]:
    cmd = [
        str(BIN / "lerobot-train"),
        f"--dataset.repo_id=local/{data.name}",
        f"--dataset.root={data}",
        f"--policy.type={method.policy_type}",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        f"--batch_size={batch}",
        f"--steps={steps}",
        f"--save_freq={steps}",
        f"--log_freq={max(steps // 4, 1)}",
        "--env_eval_freq=0",
        "--num_workers=0",
        f"--seed={seed}",
        f"--output_dir={out}",
        "--wandb.enable=false",
    ]
    if method.policy_type == "pacer_ileed":  # Appendix B: warm-up 80 of 240 epochs
        cmd.append(f"--policy.warmup_steps={max(1, round(steps * 80 / 240))}")
    return cmd + list(method.policy_args)


LIBRARIES = ("lerobot", "torch", "numpy")
"""Distributions whose versions are part of every stage's inputs (they write, train and roll out)."""
ENV_CODE = "recipes/envs/lerobot_env_pacer_wipe"


def prepare_data(cfg: RunConfig, curations: set[str], full_circle: bool = False) -> dict:
    """Raw demonstrations and their curations; returns the curation commands (``commands``)."""
    data = cfg.data_dir(full_circle)
    raw = data / "raw"
    demo_config = cfg.demo_config(full_circle)
    demos_stage = stages.Stage.with_versions(
        raw,
        LIBRARIES,
        demos=dataclasses.asdict(demo_config),
        code=stages.source_digest("recipes/franka_wipe/demos.py", ENV_CODE),
    )
    if not demos_stage.reusable(cfg.say):
        what = "full-circle" if full_circle else "open-arc"
        cfg.say(f"generating {cfg.demos.n_demos} {what} demonstrations -> {raw}")
        write_dataset(generate_demos(demo_config), raw)
        demos_stage.done()
    raw_digest = stages.dataset_digest(raw)
    facts: dict = {"commands": {}}
    for key in sorted(curations):
        dst = data / f"curated_{key}"
        cmd = [str(BIN / "pacer-curate"), str(raw), str(dst), "--quiet", "--seed", str(cfg.curate_seed)]
        cmd += list(CURATIONS[key])
        shown = f"OUT/{data.name}/curated_{key}"
        facts["commands"][key] = " ".join(["pacer-curate", f"OUT/{data.name}/raw", shown, *cmd[4:]])
        stage = stages.Stage.with_versions(
            dst, LIBRARIES, options=cmd[4:], raw=raw_digest, code=stages.source_digest("pacer_curate")
        )
        if not stage.reusable(cfg.say):
            cfg.say(f"curating ({key}) -> {dst}")
            t0 = time.time()
            _run(cmd, data / f"curate_{key}.log")
            (data / f"curate_{key}.seconds").write_text(f"{time.time() - t0:.1f}")
            stage.done()
    return facts


def curation_quality(cfg: RunConfig, key: str, full_circle: bool = False) -> dict:
    """Detection metrics of w < 0.5 vs the ground truth, Kendall tau of phase vs time per demo, the phase."""
    from scipy.stats import kendalltau

    from pacer_curate.curation import CurationReport
    from pacer_curate.metrics import detection_metrics

    data = cfg.data_dir(full_circle)
    root = data / f"curated_{key}"
    names = ["pacer.weight", "pacer.phase", "pacer.action", "action", "ground_truth.corrupted"]
    cols = read_columns(root, names + ["episode_index", "frame_index"])
    bad = cols["ground_truth.corrupted"] > 0.5
    det: dict[str, Any] = detection_metrics(cols["pacer.weight"], bad)
    # The generator is deterministic: regenerate the demos for the operator's unperturbed commands.
    clean = generate_demos(cfg.demo_config(full_circle)).clean_action.astype(np.float64)
    if clean.shape == cols["action"].shape:
        raw_err = np.linalg.norm(cols["action"] - clean, axis=1)
        tgt_err = np.linalg.norm(cols["pacer.action"] - clean, axis=1)
        det["label_error"] = {
            "raw_perturbed": float(raw_err[bad].mean()),
            "target_perturbed": float(tgt_err[bad].mean()),
            "raw_clean": float(raw_err[~bad].mean()),
            "target_clean": float(tgt_err[~bad].mean()),
        }
    taus = []
    for ep in np.unique(cols["episode_index"]):
        rows = cols["episode_index"] == ep
        taus.append(float(kendalltau(cols["frame_index"][rows], cols["pacer.phase"][rows])[0]))
    seconds = data / f"curate_{key}.seconds"
    curate_s = float(seconds.read_text()) if seconds.exists() else None
    return {**det, "kendall_tau": taus, "curate_s": curate_s, "phase": CurationReport.read(root).phase_choice}


def episode_lengths(root: Path) -> list[int]:
    ep = read_columns(root, ["episode_index"])["episode_index"].astype(int)
    return np.bincount(ep).tolist()


def train_and_eval(cfg: RunConfig, method: Method, seed: int) -> dict:
    """Train one (method, seed) with lerobot-train and roll it out, each skipped while its inputs hold."""
    data = cfg.data_dir(method.full_circle) / f"curated_{method.curation}"
    run = cfg.out / "train" / method.slug / f"seed{seed}"
    result_path = cfg.out / "eval" / method.slug / f"seed{seed}.json"
    batch, steps = train_steps(method, episode_lengths(data), cfg.epochs)
    cmd = train_command(method, data, run, seed, batch, steps)
    pretrained = run / "checkpoints" / "last" / "pretrained_model"
    _wait_for_other_run(run)
    training = stages.Stage.with_versions(
        run,
        LIBRARIES,
        command=stages.portable(cmd[1:], out=cfg.out),
        data=stages.dataset_digest(data),
        code=stages.source_digest("policies"),
    )
    if not training.reusable(cfg.say):
        cfg.say(f"training {method.name} seed {seed} ({steps} steps, batch {batch})")
        t0 = time.time()
        run.parent.mkdir(parents=True, exist_ok=True)  # lerobot-train creates `run` itself
        _lock(run).write_text(str(os.getpid()))
        _run(cmd, cfg.out / "logs" / f"train_{method.slug}_seed{seed}.log")
        (run / "train.seconds").write_text(f"{time.time() - t0:.1f}")
        training.done()
        _lock(run).unlink(missing_ok=True)
    eval_args = [str(cfg.n_rollouts), str(cfg.episode_length), str(method.arc_fraction)]
    evaluation = stages.Stage.with_versions(
        result_path,
        LIBRARIES,
        rollouts=eval_args,
        model=stages.checkpoint_digest(pretrained),
        code=stages.source_digest("recipes/franka_wipe/evaluate.py", ENV_CODE, "policies"),
    )
    if not evaluation.reusable(cfg.say):
        cfg.say(f"evaluating {method.name} seed {seed} ({cfg.n_rollouts} rollouts)")
        t0 = time.time()
        # In a subprocess: in-process torch rollouts in several worker threads were seen to hang.
        tmp = result_path.with_suffix(".rollouts.json")
        tmp.parent.mkdir(parents=True, exist_ok=True)
        eval_cmd = [sys.executable, "-m", "recipes.franka_wipe.evaluate", str(pretrained)]
        eval_cmd += [str(cfg.n_rollouts), str(cfg.episode_length), str(tmp), str(method.arc_fraction)]
        _run(eval_cmd, cfg.out / "logs" / f"eval_{method.slug}_seed{seed}.log")
        res = json.loads(tmp.read_text())
        tmp.unlink()
        res.update(
            method=method.name,
            seed=seed,
            steps=steps,
            batch=batch,
            command=" ".join(cmd),
            train_s=float((run / "train.seconds").read_text()) if (run / "train.seconds").exists() else None,
            eval_s=time.time() - t0,
            arc_fraction=method.arc_fraction,
        )
        result_path.write_text(json.dumps(res))
        evaluation.done()
    return json.loads(result_path.read_text())


def _lock(run: Path) -> Path:
    return run.parent / f"{run.name}.RUNNING.pid"


def _wait_for_other_run(run: Path) -> None:
    """If another process is training this run (its lock names a live process), wait until it is recorded.

    The lock goes only after the run's stage record is written, so a run seen here is either done or not.
    """
    lock = _lock(run)
    while lock.exists():
        try:
            os.kill(int(lock.read_text()), 0)
        except (OSError, ValueError):
            return  # stale lock: train here
        time.sleep(10)


def summarise(results: list[dict]) -> dict:
    """Per-seed means over rollouts, then mean, std and 95% CI (1.96 std / sqrt(n), as the paper) of them."""
    out: dict = {"n_seeds": len(results)}
    for key in ("rmse", "max_dev", "progress", "is_success"):
        per_seed = np.array([np.mean([float(r[key]) for r in res["rollouts"]]) for res in results])
        std = float(per_seed.std(ddof=1)) if len(per_seed) > 1 else float("nan")
        out[key] = {
            "mean": float(per_seed.mean()),
            "std": std,
            "ci95": 1.96 * std / math.sqrt(len(per_seed)) if len(per_seed) > 1 else float("nan"),
            "per_seed": per_seed.tolist(),
        }
    return out


def run(cfg: RunConfig) -> dict:
    """The whole experiment; returns everything the report needs."""
    t_start = time.time()
    ablations = cfg.ablations if cfg.ablation_seeds else ()
    full = cfg.full_circle if cfg.full_circle_seeds else ()
    rows = list(cfg.methods) + list(ablations) + list(full)
    open_keys = sorted({m.curation for m in list(cfg.methods) + list(ablations)})
    full_keys = sorted({m.curation for m in full})
    facts = prepare_data(cfg, set(open_keys))
    quality = {key: curation_quality(cfg, key) for key in open_keys}
    facts_full = prepare_data(cfg, set(full_keys), full_circle=True) if full else {"commands": {}}
    quality_full = {key: curation_quality(cfg, key, full_circle=True) for key in full_keys}
    results: dict[str, list[dict]] = {}
    order = [(m, s) for s in cfg.seeds for m in cfg.methods]
    order += [(m, s) for s in cfg.ablation_seeds for m in ablations]
    order += [(m, s) for s in cfg.full_circle_seeds for m in full]
    order.sort(key=lambda ms: ms[1])  # every row's seed 0 first: a cut-short run still covers every row
    with ThreadPoolExecutor(max_workers=max(1, cfg.jobs)) as pool:
        done = list(pool.map(lambda ms: train_and_eval(cfg, *ms), order))
    for (method, _seed), res in zip(order, done, strict=True):
        results.setdefault(method.name, []).append(res)
    return {
        "rows": [m.name for m in rows],
        "methods": [m.name for m in cfg.methods],
        "ablations": [m.name for m in ablations],
        "full_circle": [m.name for m in full],
        "ablation_seeds": list(cfg.ablation_seeds) if ablations else [],
        "full_circle_seeds": list(cfg.full_circle_seeds) if full else [],
        "summary": {name: summarise(res) for name, res in results.items()},
        "results": results,
        "quality": quality,
        "quality_full_circle": quality_full,
        "curate_commands": facts["commands"],
        "curate_commands_full_circle": facts_full["commands"],
        "wall_s": time.time() - t_start,
    }
