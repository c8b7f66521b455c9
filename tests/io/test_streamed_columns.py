"""Image columns (LeRobot's in-parquet ``image`` features) are not read into memory with the rest: the
curation holds only the columns it reads, and the writer copies the images from IN file by file. OUT is
the same bytes as when every column is read at once, through the repairs that reorder rows, and from a
LeRobot v2.1 input too."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from _cli_utils import IMAGE_KEY, make_dataset, run_cli, write_v21_dataset

from pacer_curate import dataset_io as io


@pytest.fixture(scope="module")
def image_in(tmp_path_factory) -> Path:
    # tiny data files: one per episode, so OUT is written from several IN files
    return make_dataset(
        tmp_path_factory.mktemp("images") / "in", n_episodes=4, image=True, data_files_size_in_mb=0.001
    )


def _files(root: Path) -> dict[str, bytes]:
    """Every file of OUT but the run record (it holds times and paths)."""
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != "curation.json"
    }


def _curate_both_ways(src: Path, tmp_path: Path, monkeypatch) -> tuple[dict, dict]:
    assert run_cli([src, tmp_path / "streamed", "--quiet"]) == 0
    monkeypatch.setattr(io, "STREAMED_DTYPES", ())  # every column read at once, as before streaming
    assert run_cli([src, tmp_path / "eager", "--quiet"]) == 0
    return _files(tmp_path / "streamed"), _files(tmp_path / "eager")


def test_image_columns_are_not_held_in_memory(image_in):
    src = io.read_dataset(image_in)
    assert src.streamed == [IMAGE_KEY]
    assert IMAGE_KEY not in src.table.column_names
    assert IMAGE_KEY in src.data_columns and io.SOURCE_ROW not in src.data_columns


def test_out_is_the_same_bytes_as_with_every_column_read_at_once(image_in, tmp_path, monkeypatch):
    streamed, eager = _curate_both_ways(image_in, tmp_path, monkeypatch)
    assert streamed.keys() == eager.keys()
    assert [k for k in streamed if streamed[k] != eager[k]] == []
    out = pq.read_table(sorted((tmp_path / "streamed" / "data").rglob("*.parquet")))
    assert io.SOURCE_ROW not in out.column_names
    assert out.column_names.index(IMAGE_KEY) == pq.read_schema(
        sorted((image_in / "data").rglob("*.parquet"))[0]
    ).names.index(IMAGE_KEY)
    original = pq.read_table(sorted((image_in / "data").rglob("*.parquet")))
    assert out.column(IMAGE_KEY).equals(original.column(IMAGE_KEY))


@pytest.mark.parametrize("repair", ["reversed_rows", "last_frame_in_next_file", "first_frame_in_next_file"])
def test_images_follow_their_rows_through_repairs(image_in, tmp_path, monkeypatch, repair):
    """Rows out of frame order are sorted (the images move with them); an episode whose rows straddle two
    data files makes OUT re-partition the rows (the streamed columns are then read in, for the sizes)."""
    import shutil

    src = tmp_path / "in"
    shutil.copytree(image_in, src)
    paths = sorted((src / "data").rglob("*.parquet"))
    first, second = pq.read_table(paths[0]), pq.read_table(paths[1])
    if repair == "reversed_rows":
        first = first.take(pa.array(range(first.num_rows - 1, -1, -1)))
    elif repair == "last_frame_in_next_file":  # the first episode's last frame, after the next episode
        second = pa.concat_tables([second, first.slice(first.num_rows - 1)])
        first = first.slice(0, first.num_rows - 1)
    else:  # its first frame: the images of OUT's first rows then come from IN's second file
        second = pa.concat_tables([first.slice(0, 1), second])
        first = first.slice(1)
    pq.write_table(first, paths[0])
    pq.write_table(second, paths[1])
    read = io.read_dataset(src)
    assert any("sorted them" in w for w in read.warnings)
    assert read.streamed == ([IMAGE_KEY] if repair == "reversed_rows" else [])  # re-partitioned: read in
    streamed, eager = _curate_both_ways(src, tmp_path, monkeypatch)
    assert [k for k in streamed if streamed.get(k) != eager.get(k)] == [] and streamed.keys() == eager.keys()
    out = pq.read_table(sorted((tmp_path / "streamed" / "data").rglob("*.parquet")))
    original = pq.read_table(sorted((image_in / "data").rglob("*.parquet")))
    assert out.column(IMAGE_KEY).equals(original.column(IMAGE_KEY))  # the sorted rows are IN's original order


@pytest.fixture(scope="module")
def image_in_v21(tmp_path_factory) -> Path:
    # ~0.5 MB of images per episode: OUT's 1 MB data files then hold two episodes each (all four without
    # the images' bytes)
    root = tmp_path_factory.mktemp("images_v21") / "in"
    return write_v21_dataset(root, n_episodes=4, image=True, image_bytes=12_000)


def test_v21_image_columns_are_not_held_in_memory(image_in_v21):
    src = io.read_dataset(image_in_v21)
    assert src.version == io.V21 and src.streamed == [IMAGE_KEY]
    assert IMAGE_KEY not in src.table.column_names and IMAGE_KEY in src.data_columns


def test_v21_out_is_the_same_bytes_as_with_every_column_read_at_once(image_in_v21, tmp_path, monkeypatch):
    """The same rows, images and OUT files: OUT's data files are cut by the size of every column."""
    info = json.loads((image_in_v21 / "meta" / "info.json").read_text())
    assert "data_files_size_in_mb" not in info  # v2.1 has none: OUT's files get 1 MB here
    src = tmp_path / "in"
    shutil.copytree(image_in_v21, src)
    (src / "meta" / "info.json").write_text(json.dumps({**info, "data_files_size_in_mb": 1}))
    streamed, eager = _curate_both_ways(src, tmp_path, monkeypatch)
    assert streamed.keys() == eager.keys() and [k for k in streamed if streamed[k] != eager[k]] == []
    assert len([k for k in streamed if k.startswith("data/")]) == 2
    out = pq.read_table(sorted((tmp_path / "streamed" / "data").rglob("*.parquet")))
    original = pq.read_table(sorted((image_in_v21 / "data").rglob("*.parquet")))
    assert io.SOURCE_ROW not in out.column_names
    assert out.column(IMAGE_KEY).equals(original.column(IMAGE_KEY))
