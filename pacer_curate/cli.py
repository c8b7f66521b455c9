"""``pacer-curate``: the command line. Option parsing and rendering only; the work is library code.

``pacer-curate IN OUT [options]`` calls :func:`pacer_curate.curate_dataset`; ``demo`` runs
:func:`pacer_curate.demo.run_demo`; ``inspect`` and ``report`` are dispatched to :mod:`pacer_curate.viz`.
The hyperparameter options are generated from the declarations in :mod:`pacer_curate.config`
(:func:`~pacer_curate.config.iter_params`), and so is the options table of ``docs/cli.md``
(:func:`options_markdown`).
"""

from __future__ import annotations

import importlib
import inspect
import json
import logging
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Annotated, Any

import typer

from pacer_curate import __version__
from pacer_curate.config import PRESETS, CurationConfig, ParamSpec, iter_params
from pacer_curate.locate import resolve_input, resolve_output
from pacer_curate.schema import ACTION, LOW_TRUST, STATE

HELP = """Curate the LeRobot dataset IN_REPO into a new LeRobot v3.0 dataset OUT_REPO with PACER.

PACER (progress-aligned curation) learns a task phase tau (Sec. 3.2), bins all frames by phase into B
bins and builds a robust per-bin consensus "ribbon" (medians, MAD; Sec. 3.3), scores each frame's action
against the consensus of the *other* demonstrations (leave-one-out residual, robust z, Tukey biweight
trust w; Sec. 3.4) and repairs its label toward the consensus (pseudo-label y*; Sec. 3.5).

The defaults go beyond the paper where our benchmark showed its math hurting the policy: the consensus
is conditioned on the state (an operator's correction of its own drift is kept, not flagged), the
evidence is pooled over neighbouring frames and calibrated (clean demos keep w ~ 1). --preset paper
runs the paper's math exactly. See docs/method.md and docs/results/regimes.md.

OUT has every original column, episode, task and video plus pacer.phase (tau), pacer.weight (w) and
pacer.action (y*), declared in meta/info.json with stats in meta/stats.json; the ribbon tokens go to
meta/pacer/ribbon.parquet and the run record to meta/pacer/curation.json. IN is never modified.

IN_REPO / OUT_REPO are directories, or repo ids (owner/name) resolved under $HF_LEROBOT_HOME
(or --root / --out-root). LeRobot v3.0 and v2.1 inputs are read; videos are not needed.

Other commands: `pacer-curate demo` curates built-in synthetic demonstrations with planted corruptions
and prints precision/recall/AUROC of the low-trust frames; `pacer-curate inspect OUT` opens the
diagnostics in Rerun; `pacer-curate report OUT` writes a static report. Run each with --help.
"""

PANELS = {
    "engine": "PACER hyperparameters (--preset paper gives the paper's Table 3 values)",
    "phase": "Phase scorer g_psi (Sec. 3.2)",
}
IO_PANEL = "Input / output"


# ----------------------------------------------------------------------------- options from the config


def _identifier(spec: ParamSpec) -> str:
    return spec.path.replace(".", "__")


def engine_parameters() -> list[inspect.Parameter]:
    """One keyword parameter per declared hyperparameter, annotated for typer (name, help, panel)."""
    params = []
    for spec in iter_params():
        decls = [f"{spec.option}/--no-{spec.option[2:]}"] if spec.type is bool else [spec.option]
        option = typer.Option(*decls, help=spec.describe(), rich_help_panel=PANELS[spec.panel])
        annotation = Annotated[spec.type, option]  # type: ignore[name-defined,valid-type]  # built at run time
        params.append(
            inspect.Parameter(
                _identifier(spec), inspect.Parameter.KEYWORD_ONLY, default=spec.default, annotation=annotation
            )
        )
    return params


def config_from_options(
    ctx: typer.Context, preset: str, config_file: Path | None, values: dict
) -> CurationConfig:
    """The preset, then a config file, then every option given on the command line, in that order."""
    overrides: dict[str, Any] = {}
    if config_file is not None:
        loaded = json.loads(Path(config_file).read_text())
        overrides = dict(loaded.get("hyperparameters", loaded))
    for spec in iter_params():
        name = _identifier(spec)
        source = ctx.get_parameter_source(name)  # typer may vendor click: compare the enum by name
        if source is not None and source.name != "DEFAULT":
            head, _, leaf = spec.path.rpartition(".")
            target = overrides.setdefault(head, {}) if head else overrides
            target[leaf] = values[name]
    return CurationConfig.from_preset(preset, **overrides)


# ----------------------------------------------------------------------------------------------- output


def _console_log(quiet: bool):
    from rich.console import Console

    console = Console(stderr=True)

    def log(message: str) -> None:
        if not quiet or message.startswith("warning"):
            console.print(message, markup=False, highlight=False)

    return console, log


def _fail(err: BaseException, debug: bool) -> None:
    if debug:
        raise err
    message = str(err).splitlines()[0] if str(err) else type(err).__name__
    if not isinstance(err, ValueError | OSError):
        message = f"{type(err).__name__}: {message} (run with --debug for the traceback)"
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code=1) from None


# --------------------------------------------------------------------------------------------- commands


def _io(help: str, *decls: str) -> Any:
    return typer.Option(*decls, help=help, rich_help_panel=IO_PANEL)


def curate_command(
    ctx: typer.Context,
    in_repo: Annotated[str, typer.Argument(metavar="IN_REPO", help="Input dataset: directory or repo id.")],
    out_repo: Annotated[
        str, typer.Argument(metavar="OUT_REPO", help="Output dataset: directory or repo id.")
    ],
    root: Annotated[
        Path | None,
        _io("IN's dataset folder, as LeRobot's --dataset.root (default: $HF_LEROBOT_HOME/IN_REPO)."),
    ] = None,
    revision: Annotated[str | None, _io("Hub revision of a repo-id IN_REPO that is not on disk.")] = None,
    out_root: Annotated[
        Path | None,
        _io("Where OUT_REPO is created (default: as given, or $HF_LEROBOT_HOME when IN_REPO is a repo id)."),
    ] = None,
    state_key: Annotated[
        str, _io("State feature x_{i,t} (float vector): the phase and state ribbon.")
    ] = STATE,
    action_key: Annotated[
        str, _io("Action feature a_{i,t} (float vector) that is scored and repaired.")
    ] = ACTION,
    replace_action: Annotated[
        bool,
        _io(
            "Write the repaired target y* into the action column and keep the original as pacer.action_raw, "
            "so any LeRobot policy trains on repaired labels.",
            "--replace-action",
        ),
    ] = False,
    pool_tasks: Annotated[
        bool, _io("One consensus over all tasks instead of one per task_index.", "--pool-tasks")
    ] = False,
    videos: Annotated[
        str,
        _io(
            "What OUT does with IN's videos: auto (a form LeRobot opens: keep when all exist, else complete "
            "or drop), keep (hard links), copy, drop (state-only), complete (episodes whose videos exist)."
        ),
    ] = "auto",
    engine: Annotated[
        str, _io("local, or ray: the LOO statistics on a Ray cluster (pip install pacer-curate[ray]).")
    ] = "local",
    address: Annotated[
        str | None, _io("With --engine ray: the cluster address (default: start a local one).")
    ] = None,
    jobs: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="Cores on this machine (Linux) for the aligned consensus (processes) and the learned "
            "phase (up to 2 threads); default: every usable core; 1: this process alone, one thread. The "
            "output is the same bytes whatever the number.",
            rich_help_panel=PANELS["engine"],
        ),
    ] = None,
    overwrite: Annotated[
        bool,
        _io(
            "Replace an existing OUT_REPO (a dataset or an empty folder) once the new one is done.",
            "--overwrite",
        ),
    ] = False,
    push_to_hub: Annotated[
        str | None,
        _io(
            "Push OUT to the Hub as this repo id (LeRobot's push_to_hub; IN's card and license kept).",
            "--push-to-hub",
        ),
    ] = None,
    private: Annotated[bool, _io("With --push-to-hub: create a private repo.", "--private")] = False,
    preset: Annotated[
        str,
        typer.Option(
            help=f"Named hyperparameters ({', '.join(PRESETS)}); 'paper' is the paper's math exactly. "
            "Options given on the command line override it.",
            rich_help_panel=PANELS["engine"],
        ),
    ] = "default",
    config_file: Annotated[
        Path | None,
        typer.Option(
            "--config",
            help="JSON of hyperparameters (e.g. a meta/pacer/curation.json), applied over the preset.",
            rich_help_panel=PANELS["engine"],
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars, no summary.")] = False,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print the run record as JSON on stdout only.")
    ] = False,
    inspect_after: Annotated[
        bool, typer.Option("--inspect", help="Open the result in Rerun when done.")
    ] = False,
    debug: Annotated[bool, typer.Option("--debug", help="Show full tracebacks on errors.")] = False,
    **hyperparameters: Any,
) -> None:
    from pacer_curate import hub
    from pacer_curate.curation import curate_dataset

    try:
        if preset not in PRESETS:
            raise ValueError(f"--preset {preset!r} is unknown: choose one of {', '.join(PRESETS)}")
        config = config_from_options(ctx, preset, config_file, hyperparameters)
        console, log = _console_log(quiet or as_json)
        in_path, repo_id = resolve_input(in_repo, root, log)
        if repo_id is not None and root is None and not in_path.exists():
            log(f"{repo_id} is not on disk: downloading its tables to {in_path}")
            hub.fetch_dataset(repo_id, in_path, revision=revision)
        out_path = resolve_output(out_repo, out_root, repo_id)
        report = curate_dataset(
            in_path, out_path, config, state_key=state_key, action_key=action_key,
            replace_action=replace_action, pool_tasks=pool_tasks, videos=videos, engine=engine,
            address=address, jobs=jobs, overwrite=overwrite,
            progress=not (quiet or as_json), log=log,
        )  # fmt: skip
        if push_to_hub:
            log(f"pushing {report.output} to the Hub as {push_to_hub}")
            hub.push_dataset(report.output, push_to_hub, private=private or None)
        if as_json:
            typer.echo(report.to_json())
        elif not quiet:
            console.print(*report.rich_tables())
        if inspect_after:
            importlib.import_module("pacer_curate.viz.inspect").log_curation(report.output, spawn=True)
    except KeyboardInterrupt:
        typer.echo("interrupted: no output was written", err=True)
        raise typer.Exit(code=130) from None
    except typer.Exit:
        raise
    except Exception as err:  # one line unless --debug
        _fail(err, debug)


def _with_engine_options(func):
    """``func`` with the generated hyperparameter options in place of its ``**hyperparameters``."""
    signature = inspect.signature(func, eval_str=True)
    fixed = [p for p in signature.parameters.values() if p.kind is not inspect.Parameter.VAR_KEYWORD]
    func.__signature__ = signature.replace(parameters=fixed + engine_parameters())
    func.__annotations__ = {p.name: p.annotation for p in func.__signature__.parameters.values()}
    return func


curate_app = typer.Typer(add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None)
curate_app.command(help=HELP, no_args_is_help=True)(_with_engine_options(curate_command))

demo_app = typer.Typer(add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None)


@demo_app.command(
    help="Curate the built-in synthetic demonstrations (planted corruptions + ground-truth mask) "
    f"and print precision, recall and AUROC of the low-trust frames (w < {LOW_TRUST}) against them."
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
        bool, typer.Option(help="Also curate with --preset paper (the paper's math) and print both.")
    ] = True,
) -> None:
    from pacer_curate.curation import curate_dataset
    from pacer_curate.demo import run_demo

    try:
        console, log = _console_log(quiet or as_json)
        report = run_demo(out, n_demos=episodes, seed=seed, log=log, progress=not (quiet or as_json))
        if as_json:
            typer.echo(report.to_json())
            return
        if not quiet:
            console.print(*report.rich_tables())
        paper = None
        if compare:
            config = CurationConfig.from_preset("paper", seed=seed)
            paper = curate_dataset(out / "raw", out / "curated-paper", config).detection
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        raise typer.Exit(code=130) from None
    except Exception as err:
        _fail(err, debug)
    d = report.detection
    assert d is not None  # the demo dataset has a ground-truth column
    typer.echo(
        f"low-trust frames (w < {d['threshold']}) vs planted corruptions: precision {d['precision']:.3f}, "
        f"recall {d['recall']:.3f}, AUROC {d['auroc']:.3f} ({report.summary['frames']} frames, "
        f"{d['corrupted_fraction']:.1%} corrupted, {d['flagged_fraction']:.1%} flagged)"
    )
    if paper is not None:
        typer.echo(
            f"same data with --preset paper: precision {paper['precision']:.3f}, recall "
            f"{paper['recall']:.3f}, AUROC {paper['auroc']:.3f} ({paper['flagged_fraction']:.1%} "
            "flagged); see docs/method.md"
        )


def _sigterm_to_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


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
        app = importlib.import_module(f"pacer_curate.viz.{argv[0]}").app
        app(args=argv[1:], prog_name=f"pacer-curate {argv[0]}")
    elif argv and argv[0] in ("--version", "version"):
        typer.echo(f"pacer-curate {__version__}")
    else:
        curate_app(args=argv, prog_name="pacer-curate")


if __name__ == "__main__":
    main()
