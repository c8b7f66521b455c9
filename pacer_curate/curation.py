"""The dataset-level step: read a LeRobot dataset -> curate it (Algorithm 1) -> write a new one.

:func:`curate_dataset` is the public library entry point (``pacer_curate.curate_dataset``) and what the
``pacer-curate IN OUT`` command calls; the CLI only parses options and renders the result. Reading and
writing are :mod:`pacer_curate.dataset_io`; the method on arrays is :func:`pacer_curate.pipeline.curate`.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from pacer_curate import __version__
from pacer_curate.config import CurationConfig
from pacer_curate.dataset_io import DatasetError
from pacer_curate.schema import (
    ACTION,
    CORRUPTED,
    CURATION_PATH,
    HIGH_TRUST,
    LABEL_MOVED,
    LOW_TRUST,
    PACER_COLUMNS,
    PHASE,
    RAW,
    RIBBON_PATH,
    STATE,
    TARGET,
    WEIGHT,
)


class CurationError(DatasetError):
    """A one-line user error raised while curating."""


@dataclass
class CurationReport:
    """What one curation did: the run record written to ``meta/pacer/curation.json``, as a dict.

    The record's keys are a public contract (docs/CONTRACT.md): ``input``, ``output``, ``hyperparameters``,
    ``summary``, ``episodes``, ``warnings``, ``timings_s`` and, for datasets with a ground-truth column,
    ``detection``.
    """

    record: dict[str, Any]

    @classmethod
    def read(cls, root: str | Path) -> CurationReport:
        """The run record of the curated dataset at `root` (its ``meta/pacer/curation.json``; the project's
        one reader of the file); a record that is not a JSON object is refused in one line."""
        path = Path(root) / CURATION_PATH
        try:
            record = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"{path} is not valid JSON ({err}): re-run pacer-curate to rewrite it") from None
        if not isinstance(record, dict):
            raise ValueError(f"{path} holds a {type(record).__name__}, not a run record: re-run pacer-curate")
        return cls(record)

    @property
    def phase_choice(self) -> dict[str, Any]:
        """The phase the run used and why: method, requested, normalise, verdict, reason, median tau."""
        quality = self.record.get("phase_quality", {})
        keys = ("method", "requested", "normalise", "verdict", "reason", "kendall_tau_median")
        return {k: quality.get(k) for k in keys}

    @property
    def output(self) -> Path:
        return Path(self.record["output"]["path"])

    @property
    def summary(self) -> dict[str, Any]:
        return self.record["summary"]

    @property
    def hyperparameters(self) -> dict[str, Any]:
        return self.record["hyperparameters"]

    @property
    def warnings(self) -> list[str]:
        return self.record["warnings"]

    @property
    def detection(self) -> dict[str, float] | None:
        return self.record.get("detection")

    def to_json(self) -> str:
        return json.dumps(self.record, indent=2, default=_jsonable)

    def rich_tables(self) -> list:
        """The end-of-run summary as rich tables (overview, then the most down-weighted episodes)."""
        from rich.table import Table

        from pacer_curate.metrics import describe_label_change

        record, s = self.record, self.summary
        overview = Table(title="pacer-curate", show_header=False, title_justify="left")
        overview.add_row(
            "input", f"{record['input']['path']} (LeRobot {record['input']['codebase_version']})"
        )
        overview.add_row("output", f"{record['output']['path']} (LeRobot v3.0)")
        overview.add_row("episodes / frames", f"{s['episodes']} / {s['frames']}")
        overview.add_row("mean trust w", f"{s['mean_weight']:.3f}")
        overview.add_row(f"down-weighted (w < {s['low_weight_threshold']})", f"{s['frac_low_weight']:.1%}")
        overview.add_row("frames without LOO support", str(s["frames_without_support"]))
        moved = describe_label_change(s)
        if moved is not None:  # records written before 2026-12-22 do not have it
            overview.add_row("labels moved", moved)
        quality = record.get("phase_quality")
        if quality:
            taus = [t for t in quality["kendall_tau"].values() if t is not None]
            median = f", median Kendall tau {np.median(taus):.2f}" if taus else ""
            overview.add_row("phase", f"{quality.get('method', '')} {quality['verdict']}{median}".strip())
        v = record.get("videos", {})
        if v:
            overview.add_row(
                "videos", f"{v['linked']} linked, {v['copied']} copied, {len(v['missing'])} missing"
            )
        if self.detection is not None:
            d = self.detection
            overview.add_row(
                "vs ground_truth.corrupted",
                f"precision {d['precision']:.3f}  recall {d['recall']:.3f}  AUROC {d['auroc']:.3f}",
            )
        timings = "  ".join(f"{k} {v:.2f}" for k, v in record.get("timings_s", {}).items())
        overview.add_row("time per stage (s)", timings)
        worst = sorted(record["episodes"], key=lambda e: (-e["frac_low_weight"], e["mean_weight"]))[:5]
        table = Table(title="most down-weighted episodes", title_justify="left")
        for col in ("episode", "task", "frames", "mean w", f"w < {LOW_TRUST}", "labels moved"):
            table.add_column(col, justify="right")
        for e in worst:
            row = (e["episode_index"], e.get("task_index", "-"), e["frames"])
            moved = f"{e['label_change']:.1%}" if "label_change" in e else "-"
            table.add_row(*map(str, row), f"{e['mean_weight']:.3f}", f"{e['frac_low_weight']:.1%}", moved)
        return [overview, table]


def episode_summaries(
    weight: np.ndarray,
    episode: np.ndarray,
    task: np.ndarray | None,
    label_change: np.ndarray | None = None,
) -> list[dict]:
    """Per episode: frames, mean trust w, the fraction of frames with w < LOW_TRUST and, given the frames'
    ||y* - a|| relative to the dataset's mean ||a|| (``label_change``), its mean over the episode."""
    episodes, inverse, frames = np.unique(episode, return_inverse=True, return_counts=True)
    mean_w = np.bincount(inverse, weights=weight) / frames
    low = np.bincount(inverse, weights=(weight < LOW_TRUST).astype(np.float64)) / frames
    moved = None if label_change is None else np.bincount(inverse, weights=label_change) / frames
    first = np.unique(inverse, return_index=True)[1]
    rows = []
    for k, e in enumerate(episodes):
        row = {
            "episode_index": int(e),
            "frames": int(frames[k]),
            "mean_weight": float(mean_w[k]),
            "frac_low_weight": float(low[k]),
        }
        if moved is not None:
            row["label_change"] = float(moved[k])
        if task is not None:
            row["task_index"] = int(task[first[k]])
        rows.append(row)
    return rows


def merge_phase_quality(reports: dict[int, dict]) -> dict[str, Any]:
    """One ``phase_quality`` entry for the run record: every episode's Kendall tau, one verdict, per group.

    ``verdict`` is ``ok`` when every task's phase is ok, else ``task G: VERDICT`` for each task that is not
    (a pooled run has the single group -1 and gives that group's verdict as it is).
    """
    if len(reports) == 1:
        (report,) = reports.values()
        return {**report, "groups": {str(g): r["verdict"] for g, r in reports.items()}}
    taus = {ep: tau for r in reports.values() for ep, tau in r["kendall_tau"].items()}
    bad = [f"task {g}: {r['verdict']}" for g, r in sorted(reports.items()) if r["verdict"] != "ok"]
    return {
        "verdict": "; ".join(bad) or "ok",
        "kendall_tau": dict(sorted(taus.items(), key=lambda kv: int(kv[0]))),
        "groups": {str(g): r for g, r in sorted(reports.items())},
    }


def curate_dataset(
    input: str | Path,
    output: str | Path,
    config: CurationConfig | None = None,
    *,
    state_key: str = STATE,
    action_key: str = ACTION,
    replace_action: bool = False,
    pool_tasks: bool = False,
    videos: str = "auto",
    engine: str = "local",
    address: str | None = None,
    jobs: int | None = None,
    overwrite: bool = False,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
) -> CurationReport:
    """Curate the LeRobot dataset at ``input`` into a new LeRobot v3.0 dataset at ``output``.

    Args:
        input: IN's dataset folder (v3.0 or v2.1 layout; videos are not needed). It is only read.
        output: the folder to create. It appears atomically: written to a temporary folder beside it and
            renamed into place at the end, so an error or an interrupt leaves no partial OUT.
        config: hyperparameters (default: ``CurationConfig()``).
        state_key, action_key: the features used as state x and action a.
        replace_action: write y* into the action column and keep the original as ``pacer.action_raw``.
        pool_tasks: one consensus over all tasks instead of one per ``task_index``.
        videos: what OUT does with IN's videos (:mod:`pacer_curate.videos`): ``auto`` (a form LeRobot can
            open: all videos kept when present, else the complete episodes or no cameras), ``keep`` (hard
            links), ``copy``, ``drop`` (state-only) or ``complete`` (episodes whose videos all exist).
        engine: ``local`` (this process) or ``ray`` (the exact LOO statistics in Ray tasks, same result:
            :mod:`pacer_curate.ray_engine`; needs ``pip install pacer-curate[ray]``), on the cluster at
            ``address`` (default: a local one).
        jobs: processes on this machine for the aligned consensus, threads (up to 2) for the learned phase
            (None: every usable core; the output is the same bytes whatever the number).
        overwrite: replace an existing OUT, only once the new one is complete.
        progress: progress bars on long stages.
        log: called with one-line status messages (warnings start with ``"warning: "``).

    Returns:
        A :class:`CurationReport` holding the run record (also written to ``meta/pacer/curation.json``).

    Raises:
        DatasetError: bad input or output location, with a one-line message naming the problem and the fix.
    """
    import pyarrow.parquet as pq

    from pacer_curate import dataset_io as io
    from pacer_curate.hub import LICENSE_FILES, curated_card
    from pacer_curate.metrics import detection_metrics, label_change, label_distance
    from pacer_curate.pipeline import curate
    from pacer_curate.validate import validate_source
    from pacer_curate.videos import apply_plan, plan_videos

    config = config or CurationConfig()
    log = log or (lambda message: None)
    t_start = time.perf_counter()
    in_path, out_path = Path(input), Path(output)
    io.detect_version(in_path)
    removed = io.check_output_location(in_path, out_path, overwrite=overwrite)
    if removed:
        log(f"removed {removed} leftover folder(s) of a killed run beside {out_path}")
    src = io.read_dataset(in_path)
    input_warnings = validate_source(src, state_key=state_key, action_key=action_key, pool_tasks=pool_tasks)
    for message in input_warnings:
        log(f"warning: {message}")
    plan = plan_videos(src, videos)
    if plan.message:
        log(plan.message)
    src = apply_plan(src, plan)
    log(f"read {src.root} (LeRobot {src.version}): {src.num_episodes} episodes, {src.num_frames} frames")
    if src.version != io.V30:
        log(f"input is LeRobot {src.version}: OUT is written in the v3.0 layout")
    if RAW in src.features:
        raise CurationError(
            f"{in_path} was curated with --replace-action (it has '{RAW}'); curate the original dataset"
        )
    for key in PACER_COLUMNS:
        if key in src.features:
            log(f"warning: input already has '{key}'; it is recomputed and replaced")
    state = src.vector(state_key, "state")
    action = src.vector(action_key, "action")
    episode = src.column_numpy("episode_index").astype(np.int64)
    frame_index = src.column_numpy("frame_index").astype(np.int64)
    task = src.column_numpy("task_index").astype(np.int64) if "task_index" in src.table.column_names else None
    t_read = time.perf_counter() - t_start

    group = None if pool_tasks or task is None else task
    n_tasks = 1 if group is None else int(np.unique(group).size)
    log(f"curating {'pooled' if group is None else f'{n_tasks} task(s) separately'} (seed {config.seed})")
    try:
        if engine == "ray":
            from pacer_curate.ray_engine import curate_ray

            res = curate_ray(
                state, action, episode, config, group=group, frame_index=frame_index, address=address,
                jobs=jobs,
            )  # fmt: skip
        elif engine == "local":
            res = curate(
                state, action, episode, config=config, group=group, frame_index=frame_index,
                progress=progress, jobs=jobs,
            )  # fmt: skip
        else:
            raise CurationError(f"--engine {engine!r} is unknown: choose local or ray")
    except ValueError as err:
        raise CurationError(str(err)) from err
    for message in res.warnings:
        log(f"warning: {message}")
    if config.action_frame == "auto" and "delta" in res.action_frame.values():
        log(
            f"'{action_key}' holds position targets of '{state_key}': trust and repair compare "
            f"{action_key} - {state_key} (--action-frame absolute to compare the actions as recorded)"
        )

    action_ft = src.features[action_key]
    target_ft = {"dtype": "float32", "shape": list(action_ft["shape"]), "names": action_ft.get("names")}
    scalar_ft = {"dtype": "float32", "shape": [1], "names": None}
    columns = {
        PHASE: io.NewFeature(res.phase, scalar_ft),
        WEIGHT: io.NewFeature(res.weight, scalar_ft),
        TARGET: io.NewFeature(res.target, target_ft),
    }
    if replace_action:
        columns[RAW] = io.NewFeature(action, dict(action_ft))
        columns[action_key] = io.NewFeature(res.target, dict(action_ft))

    change, scale = label_distance(action, res.target)
    summaries = episode_summaries(res.weight, episode, task, change / scale if scale > 0 else None)
    record: dict[str, Any] = {
        "tool": {"name": "pacer-curate", "version": __version__},
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "input": {
            "path": str(in_path.resolve()),
            "codebase_version": src.version,
            "fingerprint_sha256": io.fingerprint(in_path),
            "episodes": src.num_episodes,
            "frames": src.num_frames,
            "tasks": src.tasks.num_rows,
        },
        "output": {"path": str(out_path.resolve()), "codebase_version": io.V30},
        "state_key": state_key,
        "action_key": action_key,
        "replace_action": replace_action,
        "pool_tasks": pool_tasks or task is None,
        "seed": config.seed,
        "hyperparameters": config.to_dict(),
        "tangent": {str(g): t for g, t in res.tangent.items()},
        "action_frame": {str(g): f for g, f in res.action_frame.items()},
        "summary": {
            "episodes": len(summaries),
            "frames": int(len(episode)),
            "mean_weight": float(res.weight.mean()),
            "frac_low_weight": float((res.weight < LOW_TRUST).mean()),
            "low_weight_threshold": LOW_TRUST,
            "frames_without_support": int((res.support == 0).sum()),
            # how far pacer.action is from the recorded action (not in the paper)
            **label_change(change, scale, res.weight, HIGH_TRUST, LABEL_MOVED),
            "high_weight_threshold": HIGH_TRUST,
            "label_moved_threshold": LABEL_MOVED,
        },
        "warnings": [*input_warnings, *res.warnings],
        "phase_quality": merge_phase_quality(res.phase_quality),
        "episodes": summaries,
    }
    if CORRUPTED in src.table.column_names:
        truth = src.vector(CORRUPTED, "ground-truth")[:, 0] > 0.5
        record["detection"] = detection_metrics(res.weight, truth, threshold=LOW_TRUST)

    carried = {name: (in_path / name).read_bytes() for name in LICENSE_FILES if (in_path / name).is_file()}
    carried["README.md"] = curated_card(in_path, record)  # IN's dataset card + a curation section
    t_write = time.perf_counter()
    with io.atomic_directory(out_path, overwrite=overwrite) as tmp:
        (tmp / CURATION_PATH).parent.mkdir(parents=True)
        pq.write_table(res.ribbon_table(), tmp / RIBBON_PATH)
        written = io.write_curated(
            src, tmp, columns, extra_files=carried, link_videos=plan.link, progress=progress
        )
        record["videos"] = {"mode": plan.mode, **written["videos"]}
        record["timings_s"] = {
            "read": t_read,
            **res.timings,
            "write": time.perf_counter() - t_write,
            "total": time.perf_counter() - t_start,
        }
        (tmp / CURATION_PATH).write_text(json.dumps(record, indent=2, default=_jsonable))
    for missing in written["videos"]["missing"]:
        log(f"warning: video {missing} is missing in the input; OUT declares it without the file")
    return CurationReport(record)


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serializable: {type(value).__name__}")
