"""What ``--action-frame`` buys on position targets: writes docs/results/action_frame.md (about a minute).

    python -m benchmarks.action_frame              # seeds 0-5, rewrites docs/results/action_frame.md
    python -m benchmarks.action_frame --out -      # the page to stdout, no file changed
    python -m benchmarks.action_frame --seeds 0    # fewer seeds (a smoke test)

For each seed, with the normalised-time phase (the trust and the repair, not the phase estimator):

* clean teleop (``recipes.regimes.simulator.teleop_demos(30, 26, seed)``: position targets, per-demo
  posture, amplitude and pace): the repaired labels' error against the operator's noise-free command over
  the recorded labels' (1 = do no harm) for the default (``--action-frame auto``, which takes the delta
  frame here), the default with ``--action-frame absolute``, and with ``--no-repair-detrend`` (the
  repair against the consensus alone, the default from 2026-12-17 to 2026-12-24);
* slips hidden by posture (the regime simulator's base cell, 10 2-D demos with slips, recorded as position
  targets x + a / fps of a state with a 3 cm per-demo offset): AUROC of 1 - w against the planted slips,
  absolute and auto.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from pacer_curate.config import CurationConfig, PhaseConfig
from pacer_curate.frame import position_target_ratio
from pacer_curate.metrics import detection_metrics
from pacer_curate.pipeline import curate
from recipes.machine import describe_machine
from recipes.regimes.simulator import FPS, Regime, make_demos, teleop_demos

OUT = Path("docs/results/action_frame.md")
TIME = PhaseConfig(method="time")
LABEL_ROWS = {
    "default (auto: delta)": CurationConfig(phase=TIME),
    "--action-frame absolute": CurationConfig(phase=TIME, action_frame="absolute"),
    "--no-repair-detrend (auto: delta)": CurationConfig(phase=TIME, repair_detrend=False),
}


def label_errors(seed: int) -> dict[str, float]:
    state, action, episode, command = teleop_demos(30, 26, seed, with_command=True)
    raw = np.linalg.norm(action - command, axis=1).mean()
    return {
        name: float(np.linalg.norm(curate(state, action, episode, cfg).target - command, axis=1).mean() / raw)
        for name, cfg in LABEL_ROWS.items()
    } | {"ratio": position_target_ratio(state, action)}


def hidden_slips(seed: int) -> dict[str, float]:
    d = make_demos(Regime(dim=2), seed)
    offset = 0.03 * np.random.default_rng(seed).normal(size=(d.episode_index.max() + 1, 2))[d.episode_index]
    state, target = d.state + offset, d.state + offset + d.action / FPS
    return {
        frame: detection_metrics(
            curate(state, target, d.episode_index, CurationConfig(phase=TIME, action_frame=frame)).weight,
            d.corrupted,
        )["auroc"]
        for frame in ("absolute", "auto")
    } | {"ratio": position_target_ratio(state, target)}


def render(seeds: list[int], labels: list[dict], slips: list[dict], command: str, seconds: float) -> str:
    """The page: one table of :func:`label_errors` and one of :func:`hidden_slips` rows, by seed."""
    lines = [
        "# The action frame on position targets",
        "",
        f"Command: `{command}`  ",
        f"Machine: {describe_machine()}  ",
        f"Date: {time.strftime('%Y-%m-%d')}; wall time {seconds:.0f} s. Time phase; seeds {seeds}.",
        "",
        "Clean teleop, 30 26-D demos of position targets (`teleop_demos(30, 26, seed)`): the repaired labels'"
        " error against the operator's noise-free command over the recorded labels' (1 = do no harm), and"
        " median ||a - x|| / median ||x - median x|| (`frame.position_target_ratio`; `auto` takes the delta"
        " frame below 0.2).",
        "",
        f"| seed | ratio | {' | '.join(LABEL_ROWS)} |",
        "|---|---|" + "---|" * len(LABEL_ROWS),
        *(
            f"| {s} | {r['ratio']:.3f} | " + " | ".join(f"{r[k]:.2f}" for k in LABEL_ROWS) + " |"
            for s, r in zip(seeds, labels, strict=True)
        ),
        "",
        "Slips hidden by posture: the regime simulator's base cell (10 2-D demos, 2 slips each) recorded as"
        " position targets x + a / 20 Hz of a state with a 3 cm per-demo offset; AUROC of 1 - w against the"
        " planted slips.",
        "",
        "| seed | ratio | --action-frame absolute | default (auto) |",
        "|---|---|---|---|",
        *(
            f"| {s} | {r['ratio']:.3f} | {r['absolute']:.3f} | {r['auto']:.3f} |"
            for s, r in zip(seeds, slips, strict=True)
        ),
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=list(range(6)))
    p.add_argument("--out", default=str(OUT), help="markdown page, or - for stdout")
    args = p.parse_args(argv)
    t0 = time.time()
    command = "python -m benchmarks.action_frame" + "".join(
        f" {a}" for a in (argv if argv is not None else sys.argv[1:])
    )
    labels = [label_errors(s) for s in args.seeds]
    slips = [hidden_slips(s) for s in args.seeds]
    page = render(args.seeds, labels, slips, command, time.time() - t0)
    if args.out == "-":
        print(page)
    else:
        Path(args.out).write_text(page)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
