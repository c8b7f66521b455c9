"""dataset_io's hand-written readers and writers give what LeRobot's own readers, writers, statistics and
v2.1 converter give.

dataset_io keeps a reader or writer hand-written where LeRobot's needs torch, the Hub or a new folder on disk
(docs/ecosystem.md, "What dataset_io.py reuses from LeRobot and what it writes itself"); these tests pin that
the results agree: the same dicts, floats (bit for bit) and bytes.
"""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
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


# ------------------------------------------------------------------ hand-written copies of the write path
# (dataset_io writes OUT without importing torch, LeRobot or datasets: tests/io/test_torch_free.py)


def test_write_constants_are_lerobots():
    from lerobot.datasets import compute_stats, language, utils

    assert io.DEFAULT_QUANTILES == compute_stats.DEFAULT_QUANTILES
    assert (io.INFO_PATH, io.STATS_PATH, io.TASKS_PATH) == (
        utils.INFO_PATH,
        utils.STATS_PATH,
        utils.DEFAULT_TASKS_PATH,
    )
    assert io.LANGUAGE_COLUMNS == language.LANGUAGE_COLUMNS
    assert all(language.is_language_column(k) for k in io.LANGUAGE_COLUMNS)


HF_CASES = {
    "scalar": {"dtype": "float32", "shape": (1,)},
    "vector": {"dtype": "float64", "shape": (3,)},
    "vector of one (list shape)": {"dtype": "float32", "shape": [1]},
    "image": {"dtype": "image", "shape": (3, 8, 8)},
    "video": {"dtype": "video", "shape": (32, 32, 3)},
    "2d": {"dtype": "int64", "shape": (2, 3)},
    "2d list": {"dtype": "int32", "shape": [1, 1]},
    "3d": {"dtype": "uint8", "shape": (2, 3, 4)},
    "4d": {"dtype": "float16", "shape": (1, 2, 3, 4)},
    "5d": {"dtype": "bool", "shape": (1, 2, 1, 2, 1)},
    "task": {"dtype": "string", "shape": (1,)},
    **{f"dtype {d}": {"dtype": d, "shape": (2,)} for d in sorted(io._HF_DTYPES)},
    **{f"scalar {d}": {"dtype": d, "shape": (1,)} for d in sorted(io._HF_DTYPES)},
}


def _lerobot_hf(features: dict) -> dict:
    from lerobot.datasets.feature_utils import get_hf_features_from_features

    return get_hf_features_from_features(features).to_dict()


@pytest.mark.parametrize("case", sorted(HF_CASES))
def test_hf_features_entry_is_lerobots(case):
    features = {"observation.x": HF_CASES[case], "index": {"dtype": "int64", "shape": (1,)}}
    ours, theirs = io.hf_features(features), _lerobot_hf(features)
    assert ours == theirs
    assert json.dumps(ours) == json.dumps(theirs)  # key order too (the schema metadata's bytes)


def test_hf_features_of_a_whole_dataset_keep_lerobots_order_and_bytes(bases):
    src = io.read_dataset(bases["v30multi"])
    features = {k: {**ft, "shape": tuple(ft["shape"])} for k, ft in src.features.items()}
    features = {"observation.images.cam": {"dtype": "video", "shape": (8, 8, 3)}} | features
    features |= {"observation.images.wrist": {"dtype": "image", "shape": (8, 8, 3)}}
    ours, theirs = io.hf_features(features), _lerobot_hf(features)
    assert list(ours) == list(theirs)
    assert json.dumps({"info": {"features": ours}}) == json.dumps({"info": {"features": theirs}})


@pytest.mark.parametrize(
    "feature",
    [
        {"dtype": "float", "shape": (1,)},  # datasets.Value renames it float32
        {"dtype": "double", "shape": (2,)},
        {"dtype": "float32", "shape": (0,)},
        {"dtype": "float32", "shape": (np.int64(2),)},
    ],
    ids=["float", "double", "empty", "numpy int"],
)
def test_hf_features_outside_the_written_out_cases_are_lerobots(feature):
    features = {"x": feature}
    assert io.hf_features(features) == _lerobot_hf(features)


@pytest.mark.parametrize("key", ["language_persistent", "language_events"])
def test_hf_features_of_language_columns_are_lerobots(key):
    features = {"action": {"dtype": "float32", "shape": (2,)}, key: {"dtype": "string", "shape": (1,)}}
    assert json.dumps(io.hf_features(features)) == json.dumps(_lerobot_hf(features))


@pytest.mark.parametrize("shape", [(), (1, 1, 1, 1, 1, 1)])
def test_hf_features_of_an_invalid_shape_raise_as_lerobots(shape):
    features = {"x": {"dtype": "float32", "shape": shape}}
    with pytest.raises(ValueError) as theirs:
        _lerobot_hf(features)
    with pytest.raises(ValueError) as ours:
        io.hf_features(features)
    assert str(ours.value) == str(theirs.value)


def _per_episode_stats(rng, n_episodes=7):
    """LeRobot-shaped per-episode stats: vectors, a scalar, an image key, uneven counts."""
    lengths = rng.integers(2, 40, n_episodes)
    bounds = list(zip(np.r_[0, np.cumsum(lengths)[:-1]].tolist(), np.cumsum(lengths).tolist(), strict=True))
    n = int(lengths.sum())
    vector = io.episode_stats(rng.normal(size=(n, 3)), {"dtype": "float32", "shape": [3]}, bounds)
    scalar = io.episode_stats(rng.random(n).round(1), {"dtype": "float32", "shape": [1]}, bounds)
    out = []
    for e in range(n_episodes):
        count = np.array([int(lengths[e])])
        image = {
            "min": rng.random((3, 1, 1)),
            "max": rng.random((3, 1, 1)) + 1,
            "mean": rng.random((3, 1, 1)),
            "std": rng.random((3, 1, 1)),
            "count": count,
        }
        out.append({"action": vector[e], "pacer.phase": scalar[e], "observation.images.cam": image})
    for e, count in ((1, 5), (2, 9)):  # a feature in some episodes only
        out[e]["only.some"] = {k: v[:2] for k, v in vector[e].items() if k != "count"} | {
            "count": np.array([count])
        }
    del out[2]["action"]["q50"]  # a quantile missing in one episode: LeRobot drops it
    return out


def test_aggregate_stats_gives_lerobots_floats(rng):
    from lerobot.datasets.compute_stats import aggregate_stats

    stats = _per_episode_stats(rng)
    ours, theirs = io.aggregate_stats(stats), aggregate_stats(stats)
    assert sorted(ours) == sorted(theirs)
    for key in theirs:
        assert list(ours[key]) == list(theirs[key]), key  # same stat order
        for stat, value in theirs[key].items():
            assert ours[key][stat].dtype == value.dtype
            assert ours[key][stat].shape == value.shape
            np.testing.assert_array_equal(ours[key][stat], value, strict=True)
            assert ours[key][stat].tobytes() == value.tobytes(), (key, stat)  # bit for bit
    assert "q50" not in ours["action"] and "q99" in ours["action"]
    assert io.aggregate_stats([]) == aggregate_stats([]) == {}


@pytest.mark.parametrize(
    "bad",
    ["list", "zero-d", "count shape", "image shape"],
)
def test_aggregate_stats_refuses_what_lerobots_refuses(rng, bad):
    from lerobot.datasets.compute_stats import aggregate_stats

    stats = _per_episode_stats(rng, n_episodes=3)
    if bad == "list":
        stats[1]["action"]["mean"] = stats[1]["action"]["mean"].tolist()
    elif bad == "zero-d":
        stats[1]["action"]["max"] = np.float64(1.0) * np.ones(())
    elif bad == "count shape":
        stats[2]["pacer.phase"]["count"] = np.array([3, 4])
    else:
        stats[0]["observation.images.cam"]["mean"] = np.zeros(3)
    with pytest.raises(ValueError) as theirs:
        aggregate_stats(stats)
    with pytest.raises(ValueError) as ours:
        io.aggregate_stats(stats)
    assert str(ours.value) == str(theirs.value)


def test_row_group_writer_writes_lerobots_bytes(tmp_path):
    from lerobot.datasets.io_utils import write_table_one_row_group_per_episode

    episode = np.repeat([3, 4, 5, 6], [5, 1, 7, 3])
    table = pa.table(
        {
            "episode_index": pa.array(episode),
            "action": pa.FixedSizeListArray.from_arrays(pa.array(np.arange(32, dtype=np.float32)), 2),
            "task_index": pa.array(np.zeros(episode.size, dtype=np.int64)),
        }
    ).replace_schema_metadata({b"huggingface": b'{"info": {}}'})
    io.write_table_one_row_group_per_episode(table, tmp_path / "ours.parquet")
    write_table_one_row_group_per_episode(table, tmp_path / "theirs.parquet")
    assert (tmp_path / "ours.parquet").read_bytes() == (tmp_path / "theirs.parquet").read_bytes()
    assert pq.ParquetFile(tmp_path / "ours.parquet").num_row_groups == 4


def test_write_json_writes_lerobots_bytes(tmp_path):
    from lerobot.utils.io_utils import write_json

    data = {"names": ["épaule", "коло", "肘"], "x": [1.5, -0.0, 1e-300, 3], "nested": {"a": None, "b": True}}
    io.write_json(data, tmp_path / "ours" / "deep" / "f.json")  # parents created, as LeRobot's
    write_json(data, tmp_path / "theirs" / "deep" / "f.json")
    ours = (tmp_path / "ours" / "deep" / "f.json").read_bytes()
    assert ours == (tmp_path / "theirs" / "deep" / "f.json").read_bytes()
    assert "épaule".encode() in ours


@pytest.mark.parametrize("base", ["v30", "v30multi", "v21"])
def test_out_is_byte_identical_to_what_lerobots_functions_write(bases, tmp_path, monkeypatch, base):
    """The whole OUT (data files, schema metadata, info, stats, episodes, tasks) with the hand-written copies
    and with LeRobot's own functions patched in their place (the write path before they were copied)."""
    from lerobot.datasets.compute_stats import aggregate_stats
    from lerobot.datasets.io_utils import write_table_one_row_group_per_episode
    from lerobot.utils.io_utils import write_json

    def write(tag: str):
        src = io.read_dataset(bases[base])
        rng = np.random.default_rng(0)
        n = src.num_frames
        action = src.features["action"]
        columns = {
            PHASE: io.NewFeature(rng.random(n), {"dtype": "float32", "shape": [1], "names": None}),
            "pacer.action": io.NewFeature(rng.normal(size=(n, action["shape"][0])), dict(action)),
            "action": io.NewFeature(rng.normal(size=(n, action["shape"][0])), dict(action)),  # replaced
        }
        out = tmp_path / tag
        out.mkdir()
        io.write_curated(src, out, columns)
        return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}

    ours = write("ours")
    monkeypatch.setattr(io, "hf_features", _lerobot_hf)
    monkeypatch.setattr(io, "aggregate_stats", aggregate_stats)
    monkeypatch.setattr(io, "write_table_one_row_group_per_episode", write_table_one_row_group_per_episode)
    monkeypatch.setattr(io, "write_json", write_json)
    theirs = write("theirs")
    assert list(ours) == list(theirs)
    for rel in theirs:
        assert ours[rel] == theirs[rel], rel
    schema = pq.read_schema(tmp_path / "ours" / io.DATA_PATH.format(chunk_index=0, file_index=0))
    assert json.loads(schema.metadata[b"huggingface"])["info"]["features"][PHASE]["_type"] == "Value"


def test_select_episodes_stats_are_lerobots_aggregate(bases, monkeypatch):
    from lerobot.datasets.compute_stats import aggregate_stats

    from pacer_curate import videos

    src = io.read_dataset(bases["v30multi"])
    keep = np.array([0, 2, 3, 5])
    ours = videos.select_episodes(src, keep).stats
    monkeypatch.setattr(videos, "aggregate_stats", aggregate_stats)
    theirs = videos.select_episodes(src, keep).stats
    assert sorted(ours) == sorted(theirs) and ours
    for key in theirs:
        for stat in theirs[key]:
            assert ours[key][stat].tobytes() == theirs[key][stat].tobytes(), (key, stat)
