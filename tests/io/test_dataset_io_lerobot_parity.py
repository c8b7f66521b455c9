"""dataset_io's hand-written readers give what LeRobot's own readers and v2.1 converter give.

dataset_io keeps a reader where LeRobot's needs torch, the Hub or a new folder on disk (docs/ecosystem.md,
"What dataset_io.py reuses from LeRobot and what it writes itself"); these tests pin that the results agree.
"""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from _cli_utils import write_v21_dataset

from pacer_curate import dataset_io as io
from pacer_curate.schema import PHASE


def test_layout_constants_are_lerobots():
    from lerobot.datasets import utils

    assert io.DATA_PATH == utils.DEFAULT_DATA_PATH
    assert io.VIDEO_PATH == utils.DEFAULT_VIDEO_PATH
    assert io.EPISODES_PATH == utils.DEFAULT_EPISODES_PATH
    assert io.DEFAULT_CHUNK_SIZE == utils.DEFAULT_CHUNK_SIZE
    assert (utils.LEGACY_EPISODES_PATH, utils.LEGACY_TASKS_PATH, utils.LEGACY_EPISODES_STATS_PATH) == (
        "meta/episodes.jsonl",
        "meta/tasks.jsonl",
        "meta/episodes_stats.jsonl",
    )  # the names _read_v21 reads


def test_v30_reader_matches_lerobot_dataset_metadata(bases):
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    root = bases["v30multi"]  # several data and episode files, two tasks
    src = io.read_dataset(root)
    meta = LeRobotDatasetMetadata("local/v30multi", root=root)
    assert src.warnings == []
    assert src.info == meta.info.to_dict()
    assert src.tasks.to_pandas().equals(meta.tasks)
    ours = src.episodes.select([c for c in src.episodes.column_names if not c.startswith("stats/")])
    assert ours.to_pylist() == meta.episodes.to_list()
    assert sorted(src.stats) == sorted(meta.stats)
    for key, feature_stats in meta.stats.items():
        assert sorted(src.stats[key]) == sorted(feature_stats)
        for stat, value in feature_stats.items():
            np.testing.assert_array_equal(src.stats[key][stat], value)


@pytest.mark.parametrize("video", [False, True])
def test_v21_info_mapping_is_lerobots_convert_info(tmp_path, video):
    from lerobot.datasets.utils import DEFAULT_DATA_FILE_SIZE_IN_MB, DEFAULT_VIDEO_FILE_SIZE_IN_MB
    from lerobot.scripts.convert_dataset_v21_to_v30 import convert_info

    root = write_v21_dataset(tmp_path / "v21", n_episodes=3, video=video)
    convert_info(root, tmp_path / "lerobot", DEFAULT_DATA_FILE_SIZE_IN_MB, DEFAULT_VIDEO_FILE_SIZE_IN_MB)
    theirs = json.loads((tmp_path / "lerobot" / "meta" / "info.json").read_text())
    assert io._v30_info(json.loads((root / "meta" / "info.json").read_text())) == theirs
    assert io.read_dataset(root).info == theirs


def test_v21_tables_are_lerobots_converter_tables(tmp_path):
    """Tasks (same bytes), episode metadata, statistics and frames as LeRobot's v2.1 converter writes them."""
    from lerobot.scripts.convert_dataset_v21_to_v30 import (
        convert_data,
        convert_episodes_metadata,
        convert_tasks,
    )

    root = write_v21_dataset(tmp_path / "v21", n_episodes=4, dim=3)
    new = tmp_path / "lerobot"
    convert_tasks(root, new)
    convert_episodes_metadata(root, new, convert_data(root, new, 100))
    src = io.read_dataset(root)

    pq.write_table(src.tasks, tmp_path / "tasks.parquet")  # what write_curated writes
    assert (tmp_path / "tasks.parquet").read_bytes() == (new / "meta" / "tasks.parquet").read_bytes()
    episodes = pq.read_table(new / io.EPISODES_PATH.format(chunk_index=0, file_index=0))
    assert sorted(src.episodes.column_names) == sorted(episodes.column_names)
    for name in episodes.column_names:
        assert src.episodes.column(name).to_pylist() == episodes.column(name).to_pylist(), name
    theirs = json.loads((new / "meta" / "stats.json").read_text())
    assert io._serialize(src.stats) == theirs
    data = pq.read_table(new / io.DATA_PATH.format(chunk_index=0, file_index=0))
    assert [f.rel_path for f in src.data_files] == [io.DATA_PATH.format(chunk_index=0, file_index=0)]
    assert src.table.to_pylist() == data.to_pylist()


def test_stats_reader_matches_cast_stats_to_numpy():
    from lerobot.datasets.io_utils import cast_stats_to_numpy

    raw = {"action": {"min": [0.0, -1.5], "max": [2.0, 3.0], "count": [7], "q50": [1.0, 0.5]}}
    raw["x"] = {"mean": 4}
    ours, theirs = io._stats_to_numpy(raw), cast_stats_to_numpy(raw)
    assert ours.keys() == theirs.keys()
    for key in theirs:
        assert ours[key].keys() == theirs[key].keys()
        for stat in theirs[key]:
            np.testing.assert_array_equal(ours[key][stat], theirs[key][stat])
            assert ours[key][stat].dtype == theirs[key][stat].dtype


def test_stats_of_a_feature_named_with_a_slash_stay_whole():
    """Why _serialize is not LeRobot's serialize_dict: that one splits names at '/' (flatten_dict)."""
    from lerobot.datasets.utils import serialize_dict

    stats = {"observation.images/front": {"min": np.array([1.0])}}
    assert io._serialize(stats) == {"observation.images/front": {"min": [1.0]}}
    assert serialize_dict(stats) == {"observation.images": {"front": {"min": [1.0]}}}


def test_out_json_files_are_written_as_lerobots_write_json_writes_them(tmp_path):
    from lerobot.utils.io_utils import write_json

    root = write_v21_dataset(tmp_path / "v21", n_episodes=2)
    info_path = root / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["features"]["observation.state"]["names"] = ["épaule", "coude"]  # non-ASCII names, kept as UTF-8
    info_path.write_text(json.dumps(info, indent=4))
    src = io.read_dataset(root)
    out = tmp_path / "out"
    out.mkdir()
    scalar = {"dtype": "float32", "shape": [1], "names": None}
    io.write_curated(src, out, {PHASE: io.NewFeature(np.linspace(0, 1, src.num_frames), scalar)})
    for rel in ("meta/info.json", "meta/stats.json"):
        written = (out / rel).read_bytes()
        write_json(json.loads(written), tmp_path / "again" / rel)
        assert (tmp_path / "again" / rel).read_bytes() == written, rel
    assert "épaule".encode() in (out / "meta" / "info.json").read_bytes()
