"""The viz tests' hand-made dataset (tests/_viz_utils.py) is a valid LeRobot v3.0 layout: the project's
reader takes it without a repair and LeRobot's own metadata loader accepts it, so the viewers are tested on
what `pacer-curate IN OUT` really writes."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest
from _viz_utils import TASK, write_curated_fixture

from pacer_curate.dataset_io import read_dataset

CAMERA = "observation.images.front"


@pytest.fixture(scope="module", params=[False, True], ids=["plain", "camera"])
def fixture(request, tmp_path_factory: pytest.TempPathFactory):
    camera = CAMERA if request.param else None
    return write_curated_fixture(tmp_path_factory.mktemp("layout") / "curated", camera=camera)


def test_the_reader_takes_the_fixture_without_repairing_anything(fixture):
    src = read_dataset(fixture.root)
    assert src.warnings == []
    assert src.num_episodes == len(fixture.lengths) and src.num_frames == sum(fixture.lengths)
    assert src.episodes.column("length").to_pylist() == fixture.lengths


def test_lerobot_reads_the_fixture_metadata(fixture):
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    meta = LeRobotDatasetMetadata("pacer/viz-fixture", root=fixture.root)
    assert meta.total_episodes == len(fixture.lengths) and meta.total_frames == sum(fixture.lengths)
    assert list(meta.tasks.index) == [TASK]
    assert [meta.episodes[k]["length"] for k in range(len(fixture.lengths))] == fixture.lengths
    assert set(meta.stats) >= {"action", "pacer.weight"}
    if CAMERA in meta.features:
        assert meta.video_keys == [CAMERA]
        path = meta.get_video_file_path(1, CAMERA)
        assert (fixture.root / path).is_file()


def test_every_episode_lies_whole_in_the_file_its_episode_row_names(fixture):
    episodes = read_dataset(fixture.root).episodes.to_pydict()
    files = sorted(fixture.root.glob("data/chunk-*/file-*.parquet"))
    assert len(files) == 2  # more than one data file, as large datasets have
    for k, ep in enumerate(episodes["episode_index"]):
        path = fixture.root / f"data/chunk-000/file-{episodes['data/file_index'][k]:03d}.parquet"
        rows = pq.read_table(path).column("episode_index").to_numpy()
        assert int(np.sum(rows == ep)) == episodes["length"][k]
