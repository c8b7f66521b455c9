"""Unit tests of the input-integrity layer: validate_source, check_structure, the output location and
leftovers of killed runs, and byte-identical metadata across identical runs."""

from __future__ import annotations

import copy
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pyarrow as pa
import pytest
from _integrity import CONFIG, copy_base, curate_dataset, edit_info
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pacer_curate import dataset_io as io
from pacer_curate.validate import DERIVED_EPISODE_COLUMNS, check_info, check_structure, short, validate_source


@pytest.fixture(scope="module")
def v30_src(bases) -> io.SourceDataset:
    return io.read_dataset(bases["v30"])


# ------------------------------------------------------------------------------------ validate_source


def test_a_clean_dataset_gives_no_warnings(bases):
    for name in ("v30", "v30multi", "v21"):
        src = io.read_dataset(bases[name])
        assert src.warnings == []
        assert validate_source(src, state_key="observation.state", action_key="action") == []


def test_read_repairs_are_returned_by_validate_source(bases, tmp_path):
    src = copy_base(bases["v30"], tmp_path, edit_info(lambda i: i.update(total_frames=3)))
    warnings = validate_source(io.read_dataset(src))
    assert len(warnings) == 1 and "total_frames is 3 but the data has" in warnings[0]


def test_declared_but_absent_key_is_not_reported_as_present(v30_src):
    src = copy.copy(v30_src)
    src.table = v30_src.table.drop_columns(["observation.state"])
    with pytest.raises(io.DatasetError) as err:
        src.vector("observation.state", "state")
    message = str(err.value)
    assert "declared in meta/info.json but the data files have no such column" in message
    assert "present: observation.state" not in message


def test_one_episode_and_single_task_episodes_are_refused(bases, tmp_path):
    one = io.read_dataset(bases["v30"])
    one.table = one.table.filter(pa.compute.equal(one.table.column("episode_index"), 0))
    with pytest.raises(io.DatasetError, match="has 1 episode; PACER's leave-one-out consensus needs >= 2"):
        validate_source(one)
    multi = io.read_dataset(bases["v30multi"])  # 2 tasks x 3 episodes
    keep = pa.compute.is_in(multi.table.column("episode_index"), pa.array([0, 1, 2, 3]))
    multi.table = multi.table.filter(keep)
    multi.episodes = multi.episodes.slice(0, 4)
    with pytest.raises(io.DatasetError, match=r"task 1 \(\"task 1\"\) has only 1 episode.*--pool-tasks"):
        validate_source(multi)
    validate_source(multi, pool_tasks=True)


@pytest.mark.parametrize(
    ("info", "message"),
    [
        ({"fps": 0}, "fps is 0, not a positive number"),
        ({"fps": "thirty"}, 'fps is "thirty"'),
        ({"chunks_size": 0}, "chunks_size is 0"),
        ({"features": {"a": {"dtype": "float32", "shape": [0]}}}, "not a list of positive integers"),
    ],
)
def test_check_info_refusals_name_the_field_and_the_fix(tmp_path, info, message):
    base = {"fps": 30, "chunks_size": 1000, "features": {"a": {"dtype": "float32", "shape": [2]}}}
    with pytest.raises(io.DatasetError) as err:
        check_info(base | info, tmp_path / "meta" / "info.json", io.V30)
    text = str(err.value)
    assert message in text and text.startswith(str(tmp_path / "meta" / "info.json")) and "; " in text


def test_short_spells_values_as_json():
    assert short("thirty") == '"thirty"' and short(None) == "null" and short(True) == "true"
    assert short("x" * 100).endswith("...") and len(short("x" * 100)) == 40


# ----------------------------------------------------------------------------------- check_structure


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    seed=st.integers(0, 2**32 - 1),
    garble=st.sets(st.sampled_from(DERIVED_EPISODE_COLUMNS)),
    index_mode=st.sampled_from(["keep", "zero", "shift"]),
)
def test_any_row_order_and_derived_metadata_are_repaired_to_the_original(v30_src, seed, garble, index_mode):
    """Property: permuted rows, garbled derived episode columns or ``index``: repaired, with a warning."""
    rng = np.random.default_rng(seed)
    src = copy.copy(v30_src)
    src.warnings, src.info = [], copy.deepcopy(v30_src.info)
    order = rng.permutation(v30_src.num_frames)
    src.table = v30_src.table.take(pa.array(order))
    if index_mode != "keep":
        index = np.zeros(src.num_frames) if index_mode == "zero" else np.arange(src.num_frames) + 7
        src.table = src.table.set_column(
            src.table.column_names.index("index"), "index", pa.array(index, pa.int64())
        )
    episodes = v30_src.episodes
    for name in garble:
        values = rng.integers(-5, 500, episodes.num_rows)
        episodes = episodes.set_column(episodes.column_names.index(name), name, pa.array(values))
    src.episodes = episodes.take(pa.array(rng.permutation(episodes.num_rows)))
    check_structure(src)
    assert src.table.equals(v30_src.table)
    for name in (*DERIVED_EPISODE_COLUMNS, "episode_index", "tasks"):
        assert src.episodes.column(name).to_pylist() == v30_src.episodes.column(name).to_pylist(), name
    changed = not np.array_equal(order, np.arange(len(order))) or garble or index_mode != "keep"
    assert bool(src.warnings) == bool(changed)


# ------------------------------------------------------------------------------------ output location


def test_missing_parents_are_fine_and_created(bases, tmp_path):
    out = tmp_path / "a" / "b" / "out"
    assert io.check_output_location(bases["v30"], out, overwrite=False) == 0
    with io.atomic_directory(out) as tmp:
        (tmp / "x").write_text("x")
    assert (out / "x").is_file()


@pytest.mark.parametrize(
    "case", ["parent-file", "ancestor-file", "dangling-out", "dangling-parent", "file-out"]
)
def test_unwritable_outputs_are_refused_before_any_work(bases, tmp_path, case):
    (tmp_path / "file").write_text("x")
    out = {
        "parent-file": tmp_path / "file" / "out",
        "ancestor-file": tmp_path / "file" / "deeper" / "out",
        "dangling-out": tmp_path / "link",
        "dangling-parent": tmp_path / "dlink" / "out",
        "file-out": tmp_path / "file",
    }[case]
    (tmp_path / "link").symlink_to(tmp_path / "nowhere")
    (tmp_path / "dlink").symlink_to(tmp_path / "nowhere2")
    expected = {
        "parent-file": "is not a directory",
        "ancestor-file": "is not a directory",
        "dangling-out": "dangling symlink",
        "dangling-parent": "dangling symlink",
        "file-out": "is not a directory",
    }[case]
    with pytest.raises(io.DatasetError, match=expected) as err:
        io.check_output_location(bases["v30"], out, overwrite=True)
    assert "\n" not in str(err.value) and "; " in str(err.value)


def test_unwritable_parent_is_refused(bases, tmp_path, monkeypatch):
    parent = tmp_path / "ro"
    parent.mkdir()
    real_access = os.access
    monkeypatch.setattr(
        os, "access", lambda p, mode: False if str(p) == str(parent) else real_access(p, mode)
    )
    with pytest.raises(io.DatasetError, match="is not writable"):
        io.check_output_location(bases["v30"], parent / "out", overwrite=False)


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root can write anywhere")
def test_read_only_parent_is_refused(bases, tmp_path):
    parent = tmp_path / "ro"
    parent.mkdir()
    parent.chmod(0o555)
    try:
        with pytest.raises(io.DatasetError, match="is not writable"):
            io.check_output_location(bases["v30"], parent / "out", overwrite=False)
    finally:
        parent.chmod(0o755)


def test_overlapping_input_and_output_are_refused_through_symlinks(bases, tmp_path):
    src = copy_base(bases["v30"], tmp_path)
    (tmp_path / "alias").symlink_to(src)
    for out, message in [(tmp_path / "alias", "is the input"), (src / "sub" / "out", "inside the input")]:
        with pytest.raises(io.DatasetError, match=message):
            io.check_output_location(src, out, overwrite=True)
    with pytest.raises(io.DatasetError, match="inside the output"):
        io.check_output_location(src, tmp_path, overwrite=True)


def test_overwrite_onto_a_symlink_replaces_the_target_and_leaves_no_backup(bases, tmp_path):
    target = tmp_path / "real"
    (target / "meta").mkdir(parents=True)
    (target / "meta" / "info.json").write_text("{}")  # an earlier output: a dataset
    link = tmp_path / "link"
    link.symlink_to(target)
    with pytest.raises(io.DatasetError, match="already exists"):
        io.check_output_location(bases["v30"], link, overwrite=False)
    assert io.check_output_location(bases["v30"], link, overwrite=True) == 0
    with io.atomic_directory(link, overwrite=True) as tmp:
        (tmp / "new.txt").write_text("new")
    assert link.is_symlink() and sorted(p.name for p in link.iterdir()) == ["new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]


def dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_stale_leftovers_of_dead_runs_are_removed_and_counted(bases, tmp_path):
    out = tmp_path / "out"
    dead, alive = dead_pid(), os.getpid()
    names = {
        f".out.{dead}-abcd1234.pacer-tmp": True,  # killed run
        f".out.pacer-old-{dead}-0123abcd": True,  # killed during the swap
        ".out.zz9_yy8x.pacer-tmp": True,  # older version, no pid, old
        ".out.pacer-old-89abcdef": True,
        f".out.{alive}-abcd1234.pacer-tmp": False,  # a run in progress
        ".out.fresh123.pacer-tmp": False,  # older version, recent: may be running
        f".other.{dead}-abcd1234.pacer-tmp": False,  # another OUT's
        ".out.notours": False,
        f".out.{dead}-abcd1234.pacer-tmp.bak": False,
    }
    old = time.time() - 2 * io.PIDLESS_STALE_S
    for name in names:
        (tmp_path / name).mkdir()
        ((tmp_path / name) / "data.parquet").write_text("partial")
        if "zz9" in name or "89abcdef" in name:
            os.utime(tmp_path / name, (old, old))
    (tmp_path / f".out.{dead}-ffff0000.pacer-tmp").write_text("a file, not our folder")
    assert io.check_output_location(bases["v30"], out, overwrite=False) == 4
    left = {p.name for p in tmp_path.iterdir()}
    assert left == {n for n, stale in names.items() if not stale} | {f".out.{dead}-ffff0000.pacer-tmp"}


def test_a_zombie_process_counts_as_gone():
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    deadline = time.time() + 30
    while time.time() < deadline and io._process_alive(proc.pid):
        time.sleep(0.05)
    assert not io._process_alive(proc.pid)  # exited, not yet reaped: a zombie
    proc.wait()
    assert io._process_alive(os.getpid())


def test_temporary_folder_names_carry_the_pid(tmp_path):
    with pytest.raises(RuntimeError), io.atomic_directory(tmp_path / "out") as tmp:
        assert tmp.name.startswith(f".out.{os.getpid()}-") and tmp.name.endswith(".pacer-tmp")
        assert io.stale_leftovers(tmp_path / "out") == []  # our own run is in use
        raise RuntimeError
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------- determinism


def meta_files(root) -> dict[str, bytes]:
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted((root / "meta").rglob("*"))
        if p.is_file()
    }


@pytest.mark.parametrize("base", ["v30", "v21"])
def test_identical_runs_write_identical_metadata_bytes(bases, tmp_path, base):
    out = tmp_path / "out"
    runs = []
    for overwrite in (False, True):
        curate_dataset(bases[base], out, CONFIG, overwrite=overwrite)
        runs.append(meta_files(out))
    record = "meta/pacer/curation.json"
    first, second = (json.loads(r.pop(record)) for r in runs)
    for r in (first, second):
        r.pop("created_utc"), r.pop("timings_s")
    assert first == second
    assert runs[0] == runs[1]
    stats = json.loads(runs[0]["meta/stats.json"])
    assert list(stats) == sorted(stats)
    assert all(list(v) == sorted(v) for v in stats.values())
    shutil.rmtree(out)


def test_unique_pairs_is_numpys_row_wise_unique():
    from pacer_curate.validate import _unique_pairs

    rng = np.random.default_rng(4)

    for _ in range(200):
        n = int(rng.integers(0, 60))
        a, b = rng.integers(-5, 6, n), rng.integers(-3, 9, n)
        expected = np.unique(np.stack([a, b], axis=1), axis=0) if n else np.empty((0, 2), dtype=np.int64)
        np.testing.assert_array_equal(_unique_pairs(a, b), expected)
    huge = np.array([0, 2**40, 2**40]), np.array([2**40, 0, 0])  # a key beyond int64: the row-wise unique
    np.testing.assert_array_equal(_unique_pairs(*huge), [[0, 2**40], [2**40, 0]])
