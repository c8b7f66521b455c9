"""`pacer-curate inspect` and `report` on a dataset really curated by `pacer-curate IN OUT`."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest
from _viz_utils import read_rrd

from pacer_curate.viz import paths as P

pytestmark = pytest.mark.slow  # builds a LeRobot dataset and curates it (~20 s on 2 cores)


@pytest.fixture(scope="module")
def curated(tmp_path_factory: pytest.TempPathFactory):
    from pacer_curate.demo import build_demo_dataset

    root = tmp_path_factory.mktemp("real")
    raw = build_demo_dataset(root / "raw", n_demos=4, seed=1)
    _run([str(raw), str(root / "out"), "--phase-method", "time", "--quiet"])
    return root / "out"


def _run(argv: list[str]) -> None:
    """`pacer-curate ARGV` in-process; typer apps end with SystemExit(0) on success."""
    from pacer_curate.cli import main

    try:
        main(argv)
    except SystemExit as done:
        assert done.code in (0, None), f"pacer-curate {' '.join(argv)} exited with {done.code}"


def _frames(root) -> pd.DataFrame:
    files = sorted(root.glob("data/chunk-*/file-*.parquet"))
    return pd.concat([pd.read_parquet(f) for f in files]).sort_values(["episode_index", "frame_index"])


def test_inspect_through_the_cli_matches_the_curated_frames(curated, tmp_path):
    out = tmp_path / "real.rrd"
    _run(["inspect", str(curated), "--save", str(out)])
    entities, blueprints = read_rrd(out)
    assert blueprints == 1
    frames = _frames(curated)
    for ep, group in frames.groupby("episode_index"):
        weight = entities[P.episode_weight(ep, "value")]
        assert weight.rows == len(group)
        np.testing.assert_allclose(np.concatenate(weight.values), group["pacer.weight"], rtol=1e-6)
        for dim in ("vx", "vy"):
            assert entities[P.episode_action(ep, dim, "repaired")].rows == len(group)
        low = group.loc[group["pacer.weight"] < 0.5, "frame_index"].tolist()
        path = P.episode_weight(ep, "downweighted")
        assert (entities[path].times["frame_index"] if low else []) == low
        assert P.space_path(ep) in entities
    ribbon = pd.read_parquet(curated / "meta" / "pacer" / "ribbon.parquet")
    for g, rib in ribbon.groupby("group"):
        filled = int((rib["count"] > 0).sum())
        assert entities[P.ribbon_action(int(g), "vx", "median")].rows == filled


def test_report_through_the_cli_has_every_figure(curated, tmp_path):
    out = tmp_path / "real.html"
    _run(["report", str(curated), "--out", str(out)])
    ids = re.findall(r'<figure id="([a-z_]+)">', out.read_text())
    assert ids == ["ribbon", "heatmap", "summary", "worst_segments", "paths"]
