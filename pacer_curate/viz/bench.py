"""Time to log a large synthetic curation to an .rrd: ``python -m pacer_curate.viz.bench EPISODES FRAMES``.

The numbers are random (no engine run): this measures the bulk logging of :mod:`pacer_curate.viz.inspect`
only (``send_columns`` per entity), for docs/inspect.md.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import pandas as pd
import rerun as rr
import typer

from pacer_curate.viz.data import CuratedDataset
from pacer_curate.viz.inspect import APPLICATION_ID, build_blueprint, log_dataset


def synthetic_curation(
    episodes: int, frames: int, d_a: int = 7, bins: int = 96, seed: int = 0
) -> CuratedDataset:
    """Random curated frames: a 3-D end-effector position, ``d_a``-D action, uniform trust."""
    rng = np.random.default_rng(seed)
    n = episodes * frames
    frame_index = np.tile(np.arange(frames), episodes)
    lo = np.arange(bins) / bins
    ribbon = pd.DataFrame(
        {
            "group": -1,
            "bin": np.arange(bins),
            "phase_lo": lo,
            "phase_hi": lo + 1 / bins,
            "count": n // bins,
            "n_demos": episodes,
            "alpha_a": list(rng.normal(size=(bins, d_a))),
            "beta_a": 1.0,
            "alpha_s": list(rng.normal(size=(bins, 3))),
            "beta_s": 1.0,
            "mad": 0.1,
        }
    )
    return CuratedDataset(
        root=Path("synthetic"),
        fps=30.0,
        episode=np.repeat(np.arange(episodes), frames),
        frame_index=frame_index,
        timestamp=frame_index / 30.0,
        task_index=np.zeros(n, np.int64),
        phase=frame_index / max(frames - 1, 1),
        weight=rng.random(n),
        raw_action=rng.normal(size=(n, d_a)),
        target=rng.normal(size=(n, d_a)),
        action_names=[f"a{i}" for i in range(d_a)],
        state=rng.normal(size=(n, 3)).cumsum(axis=0),
        state_names=["ee_pos.x", "ee_pos.y", "ee_pos.z"],
        ribbon=ribbon,
    )


def main(
    episodes: Annotated[int, typer.Argument()] = 100,
    frames: Annotated[int, typer.Argument(help="Frames per episode.")] = 500,
) -> None:
    ds = synthetic_curation(episodes, frames)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.rrd"
        start = time.perf_counter()
        rec = rr.RecordingStream(APPLICATION_ID, recording_id="bench")
        rec.save(path, default_blueprint=build_blueprint(ds, 0.5))
        log_dataset(rec, ds, 0.5)
        rec.flush()
        rec.disconnect()
        seconds = time.perf_counter() - start
        size = path.stat().st_size / 1e6
    typer.echo(
        f"{episodes} episodes x {frames} frames = {episodes * frames} frames (d_a=7, 3-D state): "
        f"logged to .rrd in {seconds:.1f} s, {size:.0f} MB"
    )


if __name__ == "__main__":
    typer.run(main)
