"""``python -m recipes.franka_wipe``: the whole Franka wiping experiment, report and figures.

``--smoke`` runs a tiny version (3 demos, 1 epoch, BC and both PACER rows on the open arc and on the full
circle, one seed) into its own folder, for CI.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from .demos import DemoConfig
from .experiment import ABLATIONS, FULL_CIRCLE, METHODS, VARIANTS, RunConfig, read_columns, run
from .figures import plot_demos, plot_rollouts
from .report import write_report

NOTES = Path(__file__).with_name("notes.md")
SMOKE_ROWS = ("BC", "PACER (paper)", "PACER (default)")


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m recipes.franka_wipe", description=__doc__)
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="work folder (default outputs/franka_wipe[_smoke]); stages are reused while their inputs hold",
    )
    p.add_argument("--doc", type=Path, default=None, help="report path (default docs/results/franka_wipe.md)")
    p.add_argument("--smoke", action="store_true", help="tiny sizes (CI)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument(
        "--ablation-seeds", type=int, nargs="*", default=None, help="default: --seeds; none: no ablations"
    )
    p.add_argument(
        "--full-circle-seeds", type=int, nargs="*", default=None, help="default: --seeds; none: skip them"
    )
    p.add_argument(
        "--methods",
        nargs="+",
        default=None,
        help="subset of rows by name (default: all but the variants, which run only when named: "
        + ", ".join(repr(m.name) for m in VARIANTS)
        + ")",
    )
    p.add_argument("--no-ablations", action="store_true")
    p.add_argument("--no-full-circle", action="store_true", help="skip the full-circle rows (on by default)")
    p.add_argument("--n-demos", type=int, default=10)
    p.add_argument("--perturb-rate", type=float, default=2.0, help="perturbed segments per demo")
    p.add_argument("--perturb-magnitude", type=float, default=0.15, help="bias speed, m/s")
    p.add_argument("--perturb-length", type=int, default=12, help="frames per segment")
    p.add_argument("--perturb-direction", choices=["random", "outward"], default="random")
    p.add_argument("--demo-seed", type=int, default=0)
    p.add_argument("--epochs", type=int, default=240)
    p.add_argument("--rollouts", type=int, default=10)
    p.add_argument("--jobs", type=int, default=1, help="trainings run at the same time")
    return p.parse_args(argv)


def config_from(args: argparse.Namespace) -> RunConfig:
    demos = DemoConfig(
        n_demos=args.n_demos,
        perturb_rate=args.perturb_rate,
        perturb_magnitude=args.perturb_magnitude,
        perturb_length=args.perturb_length,
        perturb_direction=args.perturb_direction,
        seed=args.demo_seed,
    )
    seeds = tuple(args.seeds)
    abl_seeds = seeds if args.ablation_seeds is None else tuple(args.ablation_seeds)
    full_seeds = seeds if args.full_circle_seeds is None else tuple(args.full_circle_seeds)
    abl_seeds, full_seeds = () if args.no_ablations else abl_seeds, () if args.no_full_circle else full_seeds
    cfg = RunConfig(
        demos=demos,
        seeds=seeds,
        ablation_seeds=abl_seeds,
        full_circle_seeds=full_seeds,
        epochs=args.epochs,
        n_rollouts=args.rollouts,
        methods=METHODS,
        ablations=ABLATIONS if abl_seeds else (),
        full_circle=FULL_CIRCLE if full_seeds else (),
        jobs=args.jobs,
    )
    if args.smoke:
        cfg.demos = DemoConfig(n_demos=3, perturb_rate=1.0, seed=args.demo_seed)
        cfg.seeds, cfg.ablation_seeds, cfg.epochs, cfg.n_rollouts, cfg.episode_length = (0,), (), 1, 1, 40
        cfg.methods = tuple(m for m in METHODS if m.name in SMOKE_ROWS)
        cfg.ablations = ()
        if full_seeds:
            cfg.full_circle, cfg.full_circle_seeds = FULL_CIRCLE, (0,)
    if args.methods:
        known = {m.name: m for m in METHODS + ABLATIONS + FULL_CIRCLE + VARIANTS}
        unknown = [n for n in args.methods if n not in known]
        if unknown:
            raise SystemExit(f"error: unknown --methods {unknown}; choose from {list(known)}")
        full_variants = tuple(v for v in VARIANTS if v.full_circle) if cfg.full_circle else ()
        cfg.methods = tuple(
            m for m in (*cfg.methods, *VARIANTS) if m.name in args.methods and not m.full_circle
        )
        cfg.ablations = tuple(m for m in cfg.ablations if m.name in args.methods)
        cfg.full_circle = tuple(m for m in (*cfg.full_circle, *full_variants) if m.name in args.methods)
    cfg.out = args.out or Path("outputs/franka_wipe_smoke" if args.smoke else "outputs/franka_wipe")
    return cfg


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    cfg = config_from(args)
    doc = args.doc or (cfg.out / "franka_wipe.md" if args.smoke else Path("docs/results/franka_wipe.md"))
    t0 = time.time()
    result = run(cfg)
    figures = [(False, f"{doc.stem}_demos.png", "open arc")]  # next to the page, named after it
    if result["full_circle"]:
        figures.append((True, f"{doc.stem}_demos_full_circle.png", "full circle"))
    for full_circle, name, what in figures:
        cols = ["observation.state", "ground_truth.corrupted", "episode_index"]
        raw = read_columns(cfg.data_dir(full_circle) / "raw", cols)
        plot_demos(
            raw["observation.state"],
            raw["ground_truth.corrupted"] > 0.5,
            raw["episode_index"],
            doc.parent / name,
            title=f"Franka wiping demonstrations, {what} (red: perturbed command)",
        )
    paths = {name: [np.asarray(p) for p in res[0]["paths"]] for name, res in result["results"].items()}
    plot_rollouts(
        {n: paths[n] for n in result["rows"] if n in paths}, doc.parent / f"{doc.stem}_rollouts.png"
    )
    result["wall_s"] = time.time() - t0
    if not args.smoke:  # rows left out of this run still appear in the table, as "not run"
        ran = {*result["methods"], *result["full_circle"]}  # variants appear only where they ran
        variants = [v for v in VARIANTS if v.name in ran]
        result["methods"] = [m.name for m in (*METHODS, *variants) if not m.full_circle]
        result["ablations"] = [m.name for m in ABLATIONS]
        result["full_circle"] = [m.name for m in (*FULL_CIRCLE, *variants) if m.full_circle]
    command = "python -m recipes.franka_wipe " + shlex.join(sys.argv[1:] if argv is None else argv)
    # the hand-written notes of the page: notes.md for franka_wipe.md, notes_<stem>.md for another --doc
    notes_path = NOTES if doc.name == "franka_wipe.md" else NOTES.with_name(f"notes_{doc.stem}.md")
    notes = notes_path.read_text() if notes_path.exists() else ""
    text = write_report(result, cfg, command.strip(), doc, notes)
    print(text.split("## Ablations")[0])
    print(f"report: {doc}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
