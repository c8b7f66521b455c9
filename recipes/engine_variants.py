"""Which trust variant finds planted corruptions best? AUROC / precision / recall on synthetic demos.

    python -m recipes.engine_variants [--seeds 3] [--out docs/results/engine_variants.md]

Compares the paper's z = r/MAD with the centred z, and raw with pace-normalised residuals, across action
dimensions, on :func:`pacer_curate.synthetic.make_demos` demos (10 demos, 150-250 frames, so paces differ
by up to 1.7x; 1-2 planted segments of 8-14 frames per demo). Also times the engine on a larger dataset.
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np

from pacer_curate.config import CurationConfig
from pacer_curate.metrics import detection_metrics
from pacer_curate.pipeline import curate
from pacer_curate.synthetic import make_demos

VARIANTS = [("paper", "raw"), ("paper", "pace"), ("centred", "raw"), ("centred", "pace")]
DIMS = (2, 6, 14, 30)


def frames_since_slip(demos) -> np.ndarray:
    """Frames since the last corrupted frame of the same demo (10**9 before the demo's first slip)."""
    big = 10**9
    index = np.arange(len(demos.corrupted))
    episode = np.cumsum(np.r_[0, demos.episode_index[1:] != demos.episode_index[:-1]])
    last = (
        np.maximum.accumulate(np.where(demos.corrupted, episode * big + index, episode * big - 1))
        - episode * big
    )
    return np.where(last < 0, big, index - last)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path("docs/results/engine_variants.md"))
    args = parser.parse_args()
    started = time.time()
    lines = [
        "# Trust variants on synthetic demos",
        "",
        f"Command: `python -m recipes.engine_variants --seeds {args.seeds}`  ",
        f"Machine: {platform.machine()}, {platform.processor() or 'CPU'}, 2 cores, no GPU; "
        f"Python {platform.python_version()}.",
        "",
        "Mean over seeds. AUROC of 1 - w against the planted mask; precision/recall of w < 0.5; "
        "`clean w<0.5` is the fraction of clean frames down-weighted; `far clean w<0.5` the same for clean "
        "frames more than 40 frames after the end of a slip (the operator's recovery right after a slip is "
        "itself off-consensus, and is labelled clean).",
        "",
        "| d_a | z | residual | AUROC | precision | recall | clean w<0.5 | far clean w<0.5 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for dim in DIMS:
        for z_score, residual in VARIANTS:
            rows = []
            for seed in range(args.seeds):
                demos = make_demos(n_demos=10, dim=dim, seed=100 + seed)
                cfg = CurationConfig.from_preset("paper", z_score=z_score, residual=residual, seed=seed)
                res = curate(demos.state, demos.action, demos.episode_index, cfg)
                m = detection_metrics(res.weight, demos.corrupted)
                clean, far = ~demos.corrupted, frames_since_slip(demos) > 40
                low = res.weight < 0.5
                rows.append(
                    [m["auroc"], m["precision"], m["recall"], low[clean].mean(), low[clean & far].mean()]
                )
            mean = np.mean(rows, axis=0)
            line = f"| {dim} | {z_score} | {residual} | " + " | ".join(f"{v:.3f}" for v in mean) + " |"
            print(line, flush=True)
            lines.append(line)

    big = make_demos(n_demos=100, dim=14, frames=(250, 350), seed=0)
    t0 = time.perf_counter()
    res = curate(big.state, big.action, big.episode_index, CurationConfig.from_preset("paper"))
    total = time.perf_counter() - t0
    stages = ", ".join(f"{k} {v:.1f} s" for k, v in res.timings.items())
    lines += [
        "",
        f"Engine time on {len(big.state)} frames (100 demos, d = 14, default config): "
        f"{total:.1f} s ({stages}).",
        "",
        f"Wall time of this benchmark: {time.time() - started:.0f} s.",
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
