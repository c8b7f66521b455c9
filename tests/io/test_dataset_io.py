"""Unit tests of pacer_curate.dataset_io: layout mapping, column round trips and the output safety."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest
from _cli_utils import VIDEO_KEY, write_v21_dataset

from pacer_curate import dataset_io as io
from pacer_curate import schema


def test_vector_columns_round_trip_through_lerobot_layout():
    values = np.arange(12, dtype=np.float64).reshape(4, 3) / 7
    col = io.numpy_to_column(values, {"dtype": "float32", "shape": [3], "names": None})
    assert pa.types.is_fixed_size_list(col.type)
    np.testing.assert_allclose(schema.column_to_numpy(pa.chunked_array([col])), values.astype(np.float32))
    scalar = io.numpy_to_column(values[:, :1], {"dtype": "float32", "shape": [1], "names": None})
    assert scalar.type == pa.float32()  # LeRobot stores shape (1,) as a plain scalar column
    assert schema.column_to_numpy(pa.chunked_array([scalar])).shape == (4, 1)


def test_replacing_a_column_keeps_its_arrow_type():
    original = pa.array([[1.0, 2.0], [3.0, 4.0]], type=pa.list_(pa.float32()))
    new = io.numpy_to_column(np.ones((2, 2)), {"dtype": "float32", "shape": [2]}, like=original.type)
    assert new.type == original.type


def test_atomic_directory_removes_the_temporary_dir_on_error(tmp_path):
    out = tmp_path / "out"
    for exc in (RuntimeError("boom"), KeyboardInterrupt()):
        with pytest.raises(type(exc)), io.atomic_directory(out) as tmp:
            (tmp / "partial.txt").write_text("half written")
            raise exc
        assert not out.exists()
        assert list(tmp_path.iterdir()) == []


def test_atomic_directory_replaces_existing_output_only_on_success(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with pytest.raises(RuntimeError), io.atomic_directory(out, overwrite=True) as tmp:
        (tmp / "new.txt").write_text("new")
        raise RuntimeError("fail before the swap")
    assert (out / "old.txt").read_text() == "old"
    with io.atomic_directory(out, overwrite=True) as tmp:
        (tmp / "new.txt").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no temporary or backup left


@pytest.mark.parametrize(
    ("out_rel", "message"),
    [(".", "is the input"), ("inner/out", "inside the input"), ("..", "inside the output")],
)
def test_unsafe_output_locations_are_refused(tmp_path, out_rel, message):
    src = tmp_path / "data" / "in"
    src.mkdir(parents=True)
    with pytest.raises(io.DatasetError, match=message):
        io.check_output_location(src, (src / out_rel), overwrite=True)


def test_existing_output_needs_overwrite(tmp_path):
    src, out = tmp_path / "in", tmp_path / "out"
    src.mkdir()
    out.mkdir()
    with pytest.raises(io.DatasetError, match="--overwrite"):
        io.check_output_location(src, out, overwrite=False)
    io.check_output_location(src, out, overwrite=True)  # an empty folder
    (out / "meta").mkdir()
    (out / "meta" / "info.json").write_text("{}")
    io.check_output_location(src, out, overwrite=True)  # an earlier dataset


def test_overwrite_refuses_a_folder_that_is_not_a_dataset_and_leaves_it_alone(tmp_path):
    src, out = tmp_path / "in", tmp_path / "home"
    src.mkdir()
    (out / "projects").mkdir(parents=True)
    (out / "notes.txt").write_text("keep")
    with pytest.raises(
        io.DatasetError, match=r"not a LeRobot dataset \(no meta/info.json\); --overwrite"
    ) as err:
        io.check_output_location(src, out, overwrite=True)
    assert "\n" not in str(err.value)
    assert (out / "notes.txt").read_text() == "keep" and (out / "projects").is_dir()


def test_v21_layout_is_mapped_to_v30_episodes_and_video_files(tmp_path):
    root = write_v21_dataset(tmp_path / "v21", n_episodes=3, video=True)
    src = io.read_dataset(root)
    assert src.version == io.V21
    assert src.info["codebase_version"] == io.V30
    assert "total_chunks" not in src.info
    lengths = src.episodes.column("length").to_pylist()
    starts = src.episodes.column("dataset_from_index").to_pylist()
    assert starts == list(np.cumsum([0] + lengths[:-1]))
    assert src.num_frames == sum(lengths)
    assert [v.dst for v in src.videos] == [f"videos/{VIDEO_KEY}/chunk-000/file-{i:03d}.mp4" for i in range(3)]
    assert src.episodes.column(f"videos/{VIDEO_KEY}/file_index").to_pylist() == [0, 1, 2]
    assert "stats/action/mean" in src.episodes.column_names
    assert set(src.stats) >= {"observation.state", "action"}


def test_data_files_never_split_an_episode(tmp_path):
    root = write_v21_dataset(tmp_path / "v21", n_episodes=4)
    src = io.read_dataset(root)
    files = io._partition_by_episode(src.table, size_mb=0, chunks_size=2)  # force one file per episode
    episode = src.column_numpy("episode_index")
    assert len(files) == 4
    for f in files:
        assert len(set(episode[f.start : f.stop])) == 1
    assert files[2].rel_path == "data/chunk-001/file-000.parquet"  # chunks_size files per chunk


def test_unreadable_inputs_give_one_line_errors(tmp_path):
    with pytest.raises(io.DatasetError, match="does not exist"):
        io.read_dataset(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(io.DatasetError, match="not a LeRobot dataset"):
        io.read_dataset(tmp_path / "empty")
    old = tmp_path / "old" / "meta"
    old.mkdir(parents=True)
    (old / "info.json").write_text('{"codebase_version": "v1.6"}')
    with pytest.raises(io.DatasetError, match="v1.6 dataset; supported versions are v2.1, v3.0"):
        io.read_dataset(tmp_path / "old")


def test_missing_state_key_lists_float_vector_features(tmp_path):
    src = io.read_dataset(write_v21_dataset(tmp_path / "v21", n_episodes=2))
    with pytest.raises(io.DatasetError) as err:
        src.vector("observation.joints", "state")
    message = str(err.value)
    assert "\n" not in message
    assert "observation.state, action" in message
    with pytest.raises(io.DatasetError, match="not a float vector"):
        src.vector("episode_index", "state")


def test_vector_is_read_once_per_table_and_read_only(bases):
    from dataclasses import replace

    src = io.read_dataset(bases["v30"])
    state = src.vector("observation.state", "state")
    assert src.vector("observation.state", "state") is state  # validation and curation share it
    assert not state.flags.writeable  # so neither can change what the other sees
    with pytest.raises(ValueError):
        state[0, 0] = 1.0
    fewer = replace(src, table=src.table.slice(0, 5))  # a new table (e.g. --videos complete) reads anew
    np.testing.assert_array_equal(fewer.vector("observation.state", "state"), state[:5])
    assert src.vector("observation.state", "state") is state
