"""``pacer-curate demo``: the embedded default dataset, curated end to end through the real CLI path.

Builds a LeRobot v3.0 dataset with ``LeRobotDataset.create`` from :func:`pacer_curate.synthetic.make_demos`
(pace variability plus planted biased segments, paper Sec. 4) with the ground-truth column
``ground_truth.corrupted``, curates it with :func:`pacer_curate.curate_dataset` and returns the
report, whose ``detection`` entry compares the low-trust frames with the planted corruptions.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np

from pacer_curate.config import CurationConfig
from pacer_curate.curation import CurationReport, curate_dataset

DEMO_MARKER = ".pacer-demo"
"""File marking a folder as created by the demo (only such folders are replaced on a rerun)."""
DEMO_TASK = "follow the reference path"


def build_demo_dataset(root: Path, *, n_demos: int = 10, dim: int = 2, seed: int = 0, **demo_kwargs) -> Path:
    """Write the synthetic demonstrations as a LeRobot v3.0 dataset at ``root`` (must not exist).

    ``demo_kwargs`` go to :func:`pacer_curate.synthetic.make_demos` (e.g. ``frames=(30, 45)``).
    """
    import datasets
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from pacer_curate.synthetic import make_demos

    datasets.disable_progress_bars()
    demos = make_demos(n_demos=n_demos, dim=dim, seed=seed, **demo_kwargs)
    axes = ["x", "y", "z", "w"][:dim] if dim <= 4 else None
    features = {
        "observation.state": {"dtype": "float32", "shape": (dim,), "names": axes},
        "action": {"dtype": "float32", "shape": (dim,), "names": [f"v{a}" for a in axes] if axes else None},
        "ground_truth.corrupted": {"dtype": "float32", "shape": (1,), "names": None},
    }
    ds = LeRobotDataset.create(
        repo_id="pacer/demo", fps=int(round(demos.fps)), features=features, root=root, use_videos=False
    )
    for e in np.unique(demos.episode_index):
        for i in np.flatnonzero(demos.episode_index == e):
            ds.add_frame(
                {
                    "observation.state": demos.state[i].astype(np.float32),
                    "action": demos.action[i].astype(np.float32),
                    "ground_truth.corrupted": np.array([float(demos.corrupted[i])], dtype=np.float32),
                    "task": DEMO_TASK,
                }
            )
        ds.save_episode()
    ds.finalize()
    return root


def _prepare(out: Path) -> None:
    if not out.exists():
        out.mkdir(parents=True)
    elif (out / DEMO_MARKER).exists():
        for child in ("raw", "curated", "curated-paper", "curated-centred"):
            shutil.rmtree(out / child, ignore_errors=True)
    elif any(out.iterdir()):
        raise ValueError(
            f"{out} exists and was not created by the demo; pass --out to an empty or new folder"
        )
    (out / DEMO_MARKER).write_text(
        "created by `pacer-curate demo`; rerunning the demo replaces this folder\n"
    )


def run_demo(
    out: Path,
    *,
    n_demos: int = 10,
    seed: int = 0,
    config: CurationConfig | None = None,
    log: Callable[[str], None] | None = None,
    progress: bool = False,
    **demo_kwargs,
) -> CurationReport:
    """Build ``out/raw``, curate it into ``out/curated`` and return the report (with ``detection``).

    ``config`` defaults to ``CurationConfig(seed=seed)``; ``demo_kwargs`` go to ``make_demos``.
    """
    if n_demos < 2:
        raise ValueError(f"--episodes {n_demos}: PACER's leave-one-out consensus needs >= 2 demonstrations")
    out = Path(out)
    _prepare(out)
    raw = build_demo_dataset(out / "raw", n_demos=n_demos, seed=seed, **demo_kwargs)
    config = config or CurationConfig(seed=seed)
    return curate_dataset(raw, out / "curated", config, log=log, progress=progress)
