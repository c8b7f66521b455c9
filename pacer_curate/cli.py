"""``pacer-curate``: curate a LeRobot dataset into a new LeRobot v3.0 dataset with PACER (Algorithm 1).

``pacer-curate IN OUT [options]`` reads the tabular part of IN (v3.0 or v2.1), runs the engine
(:func:`pacer_curate.pipeline.curate`: phase -> ribbon -> LOO trust -> pseudo-labels) and writes OUT with
every original column, episode, task and video plus ``pacer.phase``, ``pacer.weight`` and ``pacer.action``.
``pacer-curate demo`` runs it on the built-in synthetic demonstrations; ``inspect`` and ``report`` are
dispatched to :mod:`pacer_curate.viz`. The CLI's options map one-to-one onto :class:`CurationConfig`.
"""

from __future__ import annotations

import importlib
import json
import logging
import os
import signal
import sys
import threading
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from pacer_curate import __version__
from pacer_curate.config import (
    CurationConfig,
    NoSupport,
    PhaseConfig,
    PhaseMethod,
    PhaseNorm,
    Residual,
    Tangent,
    ZScore,
)
from pacer_curate.dataset_io import DatasetError

PHASE, WEIGHT, TARGET, RAW = "pacer.phase", "pacer.weight", "pacer.action", "pacer.action_raw"
CORRUPTED = "ground_truth.corrupted"
LOW_TRUST = 0.5
"""Frames with w below this count as down-weighted in summaries (and in the detection metrics)."""

_C, _P = CurationConfig(), PhaseConfig()  # option defaults come from the dataclasses, so they cannot drift

OPTION_FIELDS = {
    "bins": "bins",
    "tukey_c": "tukey_c",
    "w_min": "w_min",
    "eps": "eps",
    "z_score": "z_score",
    "residual": "residual",
    "lambda_debias": "lambda_debias",
    "rho_0": "rho_0",
    "eta_0": "eta_0",
    "kappa": "kappa",
    "tangent": "tangent",
    "no_support": "no_support_bins",
    "leave_one_out": "leave_one_out",
    "seed": "seed",
    "phase.method": "phase_method",
    "phase.normalise": "phase_normalise",
    "phase.horizon": "phase_horizon",
    "phase.margin": "phase_margin",
    "phase.hidden": "phase_hidden",
    "phase.steps": "phase_steps",
    "phase.pairs_per_step": "phase_pairs",
    "phase.lr": "phase_lr",
}
"""CurationConfig field (``phase.*`` for PhaseConfig) -> parameter name of the curate command."""


class CurationError(DatasetError):
    """A one-line user error raised while curating."""


# --------------------------------------------------------------------------------------- path resolution


def _looks_like_repo_id(spec: str) -> bool:
    return spec.count("/") == 1 and not spec.startswith((".", "/", "~")) and all(spec.split("/"))


def resolve_input(spec: str, root: Path | None) -> tuple[Path, str | None]:
    """IN as a directory, or a repo id ``owner/name`` under ROOT (default $HF_LEROBOT_HOME)."""
    path = Path(spec).expanduser()
    if root is not None and not path.is_absolute():
        return Path(root).expanduser() / spec, spec
    if path.exists() or not _looks_like_repo_id(spec):
        return path, None
    from lerobot.utils.constants import HF_LEROBOT_HOME

    return Path(HF_LEROBOT_HOME) / spec, spec


def resolve_output(spec: str, out_root: Path | None, input_repo_id: str | None) -> tuple[Path, str]:
    """OUT as a directory; under ``--out-root``, or under $HF_LEROBOT_HOME when IN was given as a repo id."""
    path = Path(spec).expanduser()
    if out_root is not None and not path.is_absolute():
        return Path(out_root).expanduser() / spec, spec
    if input_repo_id is not None and _looks_like_repo_id(spec) and not path.exists():
        from lerobot.utils.constants import HF_LEROBOT_HOME

        return Path(HF_LEROBOT_HOME) / spec, spec
    return path, spec if _looks_like_repo_id(spec) else f"local/{path.resolve().name}"


# ---------------------------------------------------------------------------------------------- curation


def _check_episodes(src, episode: np.ndarray) -> None:
    """One-line errors for zero-length episodes, a single episode, and metadata/data mismatches."""
    lengths = np.asarray(src.episodes.column("length").to_pylist())
    ids = np.asarray(src.episodes.column("episode_index").to_pylist())
    if (lengths == 0).any():
        bad = ids[lengths == 0].tolist()
        raise CurationError(
            f"episodes {bad} have zero frames; delete them (lerobot-edit-dataset --operation.type "
            "delete_episodes) and retry"
        )
    present = np.unique(episode)
    missing = sorted(set(ids.tolist()) - set(present.tolist()))
    if missing:
        raise CurationError(f"episodes {missing[:5]} are in meta/episodes but have no frames in data/")
    if present.size < 2:
        raise CurationError(
            f"{src.root} has {present.size} episode; PACER's leave-one-out consensus needs >= 2 demos"
        )


def _check_finite(name: str, key: str, values: np.ndarray, episode: np.ndarray) -> None:
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise CurationError(
            f"{name} '{key}' has {int(bad.sum())} frames with NaN/inf values (first in episode "
            f"{int(episode[first])}); clean or drop them, or pick another --{name}-key"
        )


def episode_summaries(weight: np.ndarray, episode: np.ndarray, task: np.ndarray | None) -> list[dict]:
    """Per episode: frames, mean trust w and the fraction of frames with w < 0.5."""
    rows = []
    for e in np.unique(episode):
        mask = episode == e
        row = {
            "episode_index": int(e),
            "frames": int(mask.sum()),
            "mean_weight": float(weight[mask].mean()),
            "frac_low_weight": float((weight[mask] < LOW_TRUST).mean()),
        }
        if task is not None:
            row["task_index"] = int(task[mask][0])
        rows.append(row)
    return rows


def curate_dataset(
    in_path: Path,
    out_path: Path,
    config: CurationConfig | None = None,
    *,
    state_key: str = "observation.state",
    action_key: str = "action",
    replace_action: bool = False,
    pool_tasks: bool = False,
    overwrite: bool = False,
    progress: bool = False,
    log=None,
) -> dict:
    """Curate the LeRobot dataset at ``in_path`` into ``out_path``; returns the run record (curation.json).

    ``log`` is called with one-line status messages (warnings included). The input is only read; OUT is
    written to a temporary directory beside it and renamed into place at the end.
    """
    from pacer_curate import dataset_io as io
    from pacer_curate.pipeline import curate

    config = config or CurationConfig()
    log = log or (lambda message: None)
    t_start = time.perf_counter()
    in_path, out_path = Path(in_path), Path(out_path)
    io.detect_version(in_path)
    io.check_output_location(in_path, out_path, overwrite=overwrite)
    src = io.read_dataset(in_path)
    log(f"read {src.root} (LeRobot {src.version}): {src.num_episodes} episodes, {src.num_frames} frames")
    if src.version != io.V30:
        log(f"input is LeRobot {src.version}: OUT is written in the v3.0 layout")
    if RAW in src.features:
        raise CurationError(
            f"{in_path} was curated with --replace-action (it has '{RAW}'); curate the original dataset"
        )
    for key in (PHASE, WEIGHT, TARGET):
        if key in src.features:
            log(f"warning: input already has '{key}'; it is recomputed and replaced")
    state = src.vector(state_key, "state")
    action = src.vector(action_key, "action")
    episode = src.column_numpy("episode_index").astype(np.int64)
    frame_index = src.column_numpy("frame_index").astype(np.int64)
    task = src.column_numpy("task_index").astype(np.int64) if "task_index" in src.table.column_names else None
    _check_episodes(src, episode)
    _check_finite("state", state_key, state, episode)
    _check_finite("action", action_key, action, episode)
    t_read = time.perf_counter() - t_start

    group = None if pool_tasks or task is None else task
    n_tasks = 1 if group is None else int(np.unique(group).size)
    log(f"curating {'pooled' if group is None else f'{n_tasks} task(s) separately'} (seed {config.seed})")
    try:
        res = curate(
            state, action, episode, config=config, group=group, frame_index=frame_index, progress=progress
        )
    except ValueError as err:
        raise CurationError(str(err)) from err
    for message in res.warnings:
        log(f"warning: {message}")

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

    summaries = episode_summaries(res.weight, episode, task)
    record = {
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
        "summary": {
            "episodes": len(summaries),
            "frames": int(len(episode)),
            "mean_weight": float(res.weight.mean()),
            "frac_low_weight": float((res.weight < LOW_TRUST).mean()),
            "low_weight_threshold": LOW_TRUST,
            "frames_without_support": int((res.support == 0).sum()),
        },
        "warnings": list(res.warnings),
        "episodes": summaries,
    }
    if CORRUPTED in src.table.column_names:
        from pacer_curate.metrics import detection_metrics

        truth = src.vector(CORRUPTED, "ground-truth")[:, 0] > 0.5
        record["detection"] = detection_metrics(res.weight, truth, threshold=LOW_TRUST)

    t_write = time.perf_counter()
    with io.atomic_directory(out_path, overwrite=overwrite) as tmp:
        ribbon = res.ribbon_frame()
        (tmp / "meta" / "pacer").mkdir(parents=True)
        ribbon.to_parquet(tmp / "meta" / "pacer" / "ribbon.parquet", index=False)
        written = io.write_curated(src, tmp, columns, progress=progress)
        record["videos"] = written["videos"]
        record["timings_s"] = {
            "read": t_read,
            **res.timings,
            "write": time.perf_counter() - t_write,
            "total": time.perf_counter() - t_start,
        }
        (tmp / "meta" / "pacer" / "curation.json").write_text(json.dumps(record, indent=2, default=_jsonable))
    for missing in written["videos"]["missing"]:
        log(
            f"warning: video {missing} is missing in the input; OUT declares it without the file (copy it in)"
        )
    return record


def _jsonable(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serializable: {type(value).__name__}")


# ----------------------------------------------------------------------------------------------- output


def print_summary(record: dict, console) -> None:
    """The end-of-run table: episodes, frames, down-weighted fraction, worst episodes, time per stage."""
    from rich.table import Table

    s = record["summary"]
    overview = Table(title="pacer-curate", show_header=False, title_justify="left")
    overview.add_row("input", f"{record['input']['path']} (LeRobot {record['input']['codebase_version']})")
    overview.add_row("output", f"{record['output']['path']} (LeRobot v3.0)")
    overview.add_row("episodes / frames", f"{s['episodes']} / {s['frames']}")
    overview.add_row("mean trust w", f"{s['mean_weight']:.3f}")
    overview.add_row(f"down-weighted (w < {s['low_weight_threshold']})", f"{s['frac_low_weight']:.1%}")
    overview.add_row("frames without LOO support", str(s["frames_without_support"]))
    v = record.get("videos", {})
    if v:
        overview.add_row("videos", f"{v['linked']} linked, {v['copied']} copied, {len(v['missing'])} missing")
    if "detection" in record:
        d = record["detection"]
        overview.add_row(
            "vs ground_truth.corrupted",
            f"precision {d['precision']:.3f}  recall {d['recall']:.3f}  AUROC {d['auroc']:.3f}",
        )
    overview.add_row(
        "time per stage (s)", "  ".join(f"{k} {v:.2f}" for k, v in record.get("timings_s", {}).items())
    )
    console.print(overview)
    worst = sorted(record["episodes"], key=lambda e: (-e["frac_low_weight"], e["mean_weight"]))[:5]
    table = Table(title="most down-weighted episodes", title_justify="left")
    for col in ("episode", "task", "frames", "mean w", "w < 0.5"):
        table.add_column(col, justify="right")
    for e in worst:
        table.add_row(
            str(e["episode_index"]),
            str(e.get("task_index", "-")),
            str(e["frames"]),
            f"{e['mean_weight']:.3f}",
            f"{e['frac_low_weight']:.1%}",
        )
    console.print(table)


def _fail(err: BaseException, debug: bool) -> None:
    if debug:
        raise err
    message = str(err).splitlines()[0] if str(err) else type(err).__name__
    if not isinstance(err, ValueError | OSError):
        message = f"{type(err).__name__}: {message} (run with --debug for the traceback)"
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code=1) from None


# --------------------------------------------------------------------------------------------- commands

HELP = """Curate the LeRobot dataset IN_REPO into a new LeRobot v3.0 dataset OUT_REPO with PACER.

PACER (progress-aligned curation) learns a state-only task phase tau (Sec. 3.2), bins all frames by phase
into B bins and builds a robust per-bin consensus "ribbon" (medians, MAD; Sec. 3.3), scores each frame's
action against the consensus of the *other* demonstrations (leave-one-out residual, robust z, Tukey
biweight trust w; Sec. 3.4) and repairs its label toward the consensus (pseudo-label y*; Sec. 3.5).

OUT has every original column, episode, task and video plus pacer.phase (tau), pacer.weight (w) and
pacer.action (y*), declared in meta/info.json with stats in meta/stats.json; the ribbon tokens go to
meta/pacer/ribbon.parquet and the run record to meta/pacer/curation.json. IN is never modified.

IN_REPO / OUT_REPO are directories, or repo ids (owner/name) resolved under $HF_LEROBOT_HOME
(or --root / --out-root). LeRobot v3.0 and v2.1 inputs are read; videos are not needed.

Other commands: `pacer-curate demo` curates built-in synthetic demonstrations with planted corruptions
and prints precision/recall/AUROC of the low-trust frames; `pacer-curate inspect OUT` opens the
diagnostics in Rerun; `pacer-curate report OUT` writes a static report. Run each with --help.
"""

curate_app = typer.Typer(add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None)

_ENGINE = "PACER hyperparameters (paper Table 3 defaults)"
_PHASE = "Phase scorer g_psi (Sec. 3.2)"
_IO = "Input / output"


@curate_app.command(help=HELP, no_args_is_help=True)
def curate_command(
    in_repo: Annotated[
        str, typer.Argument(metavar="IN_REPO", help="Input LeRobot dataset: directory or repo id.")
    ],
    out_repo: Annotated[
        str, typer.Argument(metavar="OUT_REPO", help="Output dataset to create: directory or repo id.")
    ],
    root: Annotated[
        Path | None,
        typer.Option(
            help="Directory under which a repo-id IN_REPO is looked up (default $HF_LEROBOT_HOME).",
            rich_help_panel=_IO,
        ),
    ] = None,
    out_root: Annotated[
        Path | None,
        typer.Option(
            help="Directory under which OUT_REPO is created (default: as given, or $HF_LEROBOT_HOME "
            "when IN_REPO is a repo id).",
            rich_help_panel=_IO,
        ),
    ] = None,
    state_key: Annotated[
        str,
        typer.Option(
            help="State feature x_{i,t} (float vector) the phase and state ribbon use.", rich_help_panel=_IO
        ),
    ] = "observation.state",
    action_key: Annotated[
        str,
        typer.Option(
            help="Action feature a_{i,t} (float vector) that is scored and repaired.", rich_help_panel=_IO
        ),
    ] = "action",
    replace_action: Annotated[
        bool,
        typer.Option(
            "--replace-action",
            help="Write the repaired target y* into the action column and keep the original as "
            "pacer.action_raw, so any LeRobot policy trains on repaired labels.",
            rich_help_panel=_IO,
        ),
    ] = False,
    pool_tasks: Annotated[
        bool,
        typer.Option(
            "--pool-tasks",
            help="One consensus over all tasks instead of one per task_index (default: per task).",
            rich_help_panel=_IO,
        ),
    ] = False,
    overwrite: Annotated[
        bool,
        typer.Option(
            "--overwrite",
            help="Replace an existing OUT_REPO (only once the new one is complete).",
            rich_help_panel=_IO,
        ),
    ] = False,
    bins: Annotated[
        int, typer.Option(help="Number of equal phase bins B (Sec. 3.3).", rich_help_panel=_ENGINE)
    ] = _C.bins,
    tukey_c: Annotated[
        float,
        typer.Option(
            help="Tukey biweight cutoff c: w = (1 - (z/c)^2)^2 for z <= c, else 0 (Sec. 3.4).",
            rich_help_panel=_ENGINE,
        ),
    ] = _C.tukey_c,
    w_min: Annotated[
        float, typer.Option(help="Trust floor w_min: w <- max(w, w_min) (Sec. 3.4).", rich_help_panel=_ENGINE)
    ] = _C.w_min,
    eps: Annotated[
        float,
        typer.Option(help="epsilon in z = r / (MAD + eps) and y / (||y|| + eps).", rich_help_panel=_ENGINE),
    ] = _C.eps,
    z_score: Annotated[
        ZScore,
        typer.Option(
            rich_help_panel=_ENGINE,
            help="paper: z = r / MAD (Sec. 3.4); centred (not in the paper): z = max(r - median r, 0) "
            "/ MAD, keeping inliers near z = 0 whatever the action dimension.",
        ),
    ] = _C.z_score,
    residual: Annotated[
        Residual,
        typer.Option(
            rich_help_panel=_ENGINE,
            help="raw: r = ||a - alpha_a^(-i)[b]|| (Sec. 3.4); pace (not in the paper): residual of "
            "the action per unit of phase, so a merely faster demo is not flagged.",
        ),
    ] = _C.residual,
    lambda_debias: Annotated[
        float,
        typer.Option(
            help="lambda_debias in gamma = 1 - lambda_debias (1 - w): pull toward the LOO "
            "anchor alpha_a^(-i)[b] (Sec. 3.5 step 1).",
            rich_help_panel=_ENGINE,
        ),
    ] = _C.lambda_debias,
    rho_0: Annotated[
        float,
        typer.Option(
            help="rho_0: maximum sideways attenuation rho = rho_0 (1 - w) off the ribbon tangent "
            "(Sec. 3.5 step 3).",
            rich_help_panel=_ENGINE,
        ),
    ] = _C.rho_0,
    eta_0: Annotated[
        float,
        typer.Option(
            help="eta_0: maximum blend eta = eta_0 (1 - w) of the speed toward beta_a[b] (Sec. 3.5 step 4).",
            rich_help_panel=_ENGINE,
        ),
    ] = _C.eta_0,
    kappa: Annotated[
        float,
        typer.Option(
            help="kappa: EMA strength kappa_t = kappa (1 - w_t)(1 - w_{t-1}) of the temporal "
            "smoothing (Sec. 3.5 step 5; 0 = off).",
            rich_help_panel=_ENGINE,
        ),
    ] = _C.kappa,
    tangent: Annotated[
        Tangent,
        typer.Option(
            rich_help_panel=_ENGINE,
            help="Ribbon direction t_dir (Sec. 3.5 step 2): state t_s, action t_a (no sideways "
            "attenuation), or auto (t_s when actions are state velocities).",
        ),
    ] = _C.tangent,
    no_support_bins: Annotated[
        NoSupport,
        typer.Option(
            rich_help_panel=_ENGINE,
            help="(not in the paper) frames in a bin no other demo reaches: keep (w = 1, label "
            "unchanged) or widen (use the nearest bins other demos reach).",
        ),
    ] = _C.no_support,
    leave_one_out: Annotated[
        bool,
        typer.Option(
            "--leave-one-out/--no-leave-one-out",
            rich_help_panel=_ENGINE,
            help="Judge each frame against the other demos only (I_b^(-i), Sec. 3.4). "
            "--no-leave-one-out is the ablation where a demo votes for itself.",
        ),
    ] = _C.leave_one_out,
    seed: Annotated[
        int,
        typer.Option(
            help="Seed of every random choice (phase scorer init, pair sampling).", rich_help_panel=_ENGINE
        ),
    ] = _C.seed,
    phase_method: Annotated[
        PhaseMethod,
        typer.Option(
            rich_help_panel=_PHASE,
            help="learned: MLP g_psi trained with the pairwise ranking loss; time: normalised frame index.",
        ),
    ] = _P.method,
    phase_horizon: Annotated[
        int | None,
        typer.Option(
            rich_help_panel=_PHASE,
            help="With --phase-method time: tau = t / (HORIZON - 1), e.g. the env's time limit, so demos "
            "that stop early are not stretched to 1. Default: each demo's own length.",
        ),
    ] = _P.horizon,
    phase_normalise: Annotated[
        PhaseNorm,
        typer.Option(
            rich_help_panel=_PHASE,
            help="Map g_psi to tau in [0, 1]: global min-max (keeps partial progress) or per_demo.",
        ),
    ] = _P.normalise,
    phase_margin: Annotated[
        float,
        typer.Option(
            help="Ranking margin m in log(1 + exp(m - (g(x_t) - g(x_t')))).", rich_help_panel=_PHASE
        ),
    ] = _P.margin,
    phase_hidden: Annotated[
        int, typer.Option(help="Width of the two hidden layers of g_psi.", rich_help_panel=_PHASE)
    ] = _P.hidden,
    phase_steps: Annotated[
        int, typer.Option(help="Adam steps on the ranking loss.", rich_help_panel=_PHASE)
    ] = _P.steps,
    phase_pairs: Annotated[
        int, typer.Option(help="Pairs (t > t') sampled within demos per step.", rich_help_panel=_PHASE)
    ] = _P.pairs_per_step,
    phase_lr: Annotated[
        float, typer.Option(help="Adam learning rate of g_psi.", rich_help_panel=_PHASE)
    ] = _P.lr,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars, no summary.")] = False,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print the run record (curation.json) as JSON on stdout only.")
    ] = False,
    inspect: Annotated[
        bool,
        typer.Option("--inspect", help="Open the diagnostics in Rerun when done (pacer-curate inspect OUT)."),
    ] = False,
    debug: Annotated[bool, typer.Option("--debug", help="Show full tracebacks on errors.")] = False,
) -> None:
    values = {k: v for k, v in locals().items() if k in OPTION_FIELDS.values()}
    try:
        config = config_from_options(values)
        in_path, repo_id = resolve_input(in_repo, root)
        out_path, _ = resolve_output(out_repo, out_root, repo_id)
        record = run_and_report(
            in_path,
            out_path,
            config,
            quiet=quiet,
            as_json=as_json,
            state_key=state_key,
            action_key=action_key,
            replace_action=replace_action,
            pool_tasks=pool_tasks,
            overwrite=overwrite,
        )
        if inspect:
            _inspect(Path(record["output"]["path"]))
    except KeyboardInterrupt:
        typer.echo("interrupted: no output was written", err=True)
        raise typer.Exit(code=130) from None
    except typer.Exit:
        raise
    except Exception as err:  # one line unless --debug
        _fail(err, debug)


def config_from_options(values: dict) -> CurationConfig:
    """CurationConfig from the command's parameters (inverse of :data:`OPTION_FIELDS`)."""
    top, phase = {}, {}
    for field_name, param in OPTION_FIELDS.items():
        if field_name.startswith("phase."):
            phase[field_name.split(".")[1]] = values[param]
        else:
            top[field_name] = values[param]
    return CurationConfig(phase=PhaseConfig(**phase), **top)


def run_and_report(
    in_path: Path, out_path: Path, config: CurationConfig, *, quiet: bool, as_json: bool, **kw
) -> dict:
    """Run :func:`curate_dataset` with status lines, a summary table (stderr) or JSON (stdout)."""
    from rich.console import Console

    console = Console(stderr=True)
    chatty = not quiet and not as_json

    def log(message: str) -> None:
        if chatty or message.startswith("warning"):
            console.print(message, markup=False, highlight=False)

    record = curate_dataset(in_path, out_path, config, progress=chatty, log=log, **kw)
    if as_json:
        typer.echo(json.dumps(record, indent=2, default=_jsonable))
    elif not quiet:
        print_summary(record, console)
    return record


def _inspect(out_path: Path) -> None:
    try:
        inspect_mod = importlib.import_module("pacer_curate.viz.inspect")
    except ImportError as err:
        raise CurationError(
            f"--inspect needs pacer_curate.viz.inspect ({err}); run pacer-curate inspect later"
        ) from err
    inspect_mod.log_curation(out_path, spawn=True)


demo_app = typer.Typer(add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None)


@demo_app.command(
    help="Curate the built-in synthetic demonstrations (planted corruptions + ground-truth mask) "
    "and print precision, recall and AUROC of the low-trust frames (w < 0.5) against them."
)
def demo_command(
    out: Annotated[Path, typer.Option(help="Folder for the demo: OUT/raw (input) and OUT/curated.")] = Path(
        "outputs/demo"
    ),
    episodes: Annotated[int, typer.Option(help="Number of synthetic demonstrations.")] = 10,
    seed: Annotated[int, typer.Option(help="Seed of the demonstrations and of PACER.")] = 0,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Only the metrics line.")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the run record as JSON on stdout.")] = False,
    debug: Annotated[bool, typer.Option("--debug", help="Show full tracebacks on errors.")] = False,
    compare: Annotated[
        bool, typer.Option(help="Also curate with the centred z-score (not in the paper) and print both.")
    ] = True,
) -> None:
    from pacer_curate.demo import run_demo

    try:
        record = run_demo(out, n_demos=episodes, seed=seed, quiet=quiet, as_json=as_json)
        centred = None
        if compare and not as_json:
            centred = run_and_report(
                out / "raw",
                out / "curated-centred",
                CurationConfig(seed=seed, z_score="centred"),
                quiet=True,
                as_json=False,
            )
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        raise typer.Exit(code=130) from None
    except Exception as err:
        _fail(err, debug)
    if as_json:
        return
    d = record["detection"]
    typer.echo(
        f"low-trust frames (w < {d['threshold']}) vs planted corruptions: precision {d['precision']:.3f}, "
        f"recall {d['recall']:.3f}, AUROC {d['auroc']:.3f} ({record['summary']['frames']} frames, "
        f"{d['corrupted_fraction']:.1%} corrupted, {d['flagged_fraction']:.1%} flagged)"
    )
    if centred is not None:
        c = centred["detection"]
        typer.echo(
            f"same data with --z-score centred: precision {c['precision']:.3f}, recall {c['recall']:.3f}, "
            f"AUROC {c['auroc']:.3f} ({c['flagged_fraction']:.1%} flagged); see docs/method.md"
        )


def _sigterm_to_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def _subapp(module: str, command: str) -> typer.Typer:
    try:
        return importlib.import_module(module).app
    except ImportError as err:
        typer.echo(
            f"error: `pacer-curate {command}` is not available ({err}); reinstall pacer-curate", err=True
        )
        raise SystemExit(1) from None


def main(argv: list[str] | None = None) -> None:
    """Console script: ``demo`` / ``inspect`` / ``report`` subcommands, otherwise ``IN_REPO OUT_REPO``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if hasattr(signal, "SIGTERM") and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _sigterm_to_interrupt)  # a killed run cleans up like Ctrl-C
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    if "--debug" not in argv:  # curation reads no video: LeRobot's torchcodec fallback notice is noise here
        logging.getLogger("lerobot.utils.import_utils").setLevel(logging.ERROR)
    if argv and argv[0] == "demo":
        demo_app(args=argv[1:], prog_name="pacer-curate demo")
    elif argv and argv[0] in ("inspect", "report"):
        _subapp(f"pacer_curate.viz.{argv[0]}", argv[0])(args=argv[1:], prog_name=f"pacer-curate {argv[0]}")
    elif argv and argv[0] in ("--version", "version"):
        typer.echo(f"pacer-curate {__version__}")
    else:
        curate_app(args=argv, prog_name="pacer-curate")


if __name__ == "__main__":
    main()
