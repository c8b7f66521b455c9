"""`python -m recipes.hopper`: the Hopper-v4 experiment (paper Table 1) -> docs/results/hopper.md + figure.

python -m recipes.hopper                      # full protocol (10 demos, 5 methods x 3 seeds x 10 episodes)
python -m recipes.hopper --smoke --work /tmp/h  # tiny sizes, seconds to minutes (CI)
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from .experiment import METHODS, Plan, Runner, smoke_plan
from .report import write_report

ROOT = Path(__file__).resolve().parents[2]


def parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m recipes.hopper", description=__doc__.splitlines()[0])
    p.add_argument("--smoke", action="store_true", help="tiny sizes; writes the doc into --work, not docs/")
    p.add_argument(
        "--work",
        type=Path,
        default=None,
        help="work directory (default outputs/hopper[_smoke]); its stages are reused while their inputs hold",
    )
    p.add_argument("--doc", type=Path, default=None, help="results markdown (default docs/results/hopper.md)")
    p.add_argument("--n-demos", type=int)
    p.add_argument("--episode-length", type=int)
    p.add_argument("--seeds", type=int, nargs="+")
    p.add_argument("--episodes", type=int, help="evaluation episodes per seed and setting")
    p.add_argument("--epochs", type=float, help="training epochs over the demo frames (paper: 240)")
    p.add_argument("--steps", type=int, help="optimiser steps for every method (overrides --epochs)")
    p.add_argument("--batch-size", type=int)
    p.add_argument("--methods", nargs="+", choices=METHODS)
    p.add_argument("--eval-backend", choices=("inprocess", "lerobot-eval"))
    p.add_argument("--train-backend", choices=("lerobot-train", "inprocess"))
    p.add_argument(
        "--curate-args",
        default=None,
        help='pacer-curate options (default "--preset paper"; "" curates with the defaults)',
    )
    p.add_argument("--jobs", type=int, help="trainings run at the same time (lerobot-train backend)")
    p.add_argument("--fresh", action="store_true", help="delete the work directory first")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse(argv)
    plan = smoke_plan() if args.smoke else Plan()
    for name in (
        "n_demos",
        "episode_length",
        "episodes",
        "epochs",
        "steps",
        "batch_size",
        "eval_backend",
        "train_backend",
        "jobs",
    ):
        if getattr(args, name) is not None:
            setattr(plan, name, getattr(args, name))
    if args.seeds:
        plan.seeds = tuple(args.seeds)
    if args.curate_args is not None:
        plan.curate_args = tuple(shlex.split(args.curate_args))
    if args.methods:
        plan.methods = tuple(args.methods)
    if "pacer" not in plan.methods:
        raise SystemExit("error: --methods must include pacer (the claim compares it with the baselines)")
    work = args.work or ROOT / ("outputs/hopper_smoke" if args.smoke else "outputs/hopper")
    doc = args.doc or (work / "hopper.md" if args.smoke else ROOT / "docs/results/hopper.md")
    figure = doc.with_name(doc.stem + "_returns.png")
    if args.fresh:
        import shutil

        shutil.rmtree(work, ignore_errors=True)
    runner = Runner(plan, work)
    result = runner.run_all()
    command = "python -m recipes.hopper " + shlex.join(argv if argv is not None else sys.argv[1:])
    out = write_report(result, work, doc, figure, command.strip())
    for setting, c in out["claim"].items():
        print(f"[hopper] {setting}: PACER gain over {c['best_baseline']} = {100 * c['gain']:+.1f}%")
    print(f"[hopper] wrote {doc} and {figure}")


if __name__ == "__main__":
    main()
