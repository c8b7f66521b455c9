"""Harness of the input-integrity tests: mutate a copy of a base dataset, curate it, judge the outcome.

Every case must end in one of two ways:

- a refusal: one :class:`DatasetError` line that names a file or folder of IN (or OUT), says what is wrong
  and how to fix it (``WHAT; FIX``), carries no exception class name, and leaves no OUT and nothing beside it;
- a valid OUT that LeRobot reads back with the same frames per episode as the input (read independently of
  pacer_curate, straight from the input's parquet files), with a warning where the input was repaired.
"""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pacer_curate import dataset_io as io
from pacer_curate.config import CurationConfig, PhaseConfig
from pacer_curate.validate import validate_source

try:  # the lead moves it to pacer_curate.curate_dataset (same arguments)
    from pacer_curate import curate_dataset
except ImportError:  # pragma: no cover - older layout
    from pacer_curate.cli import curate_dataset

CONFIG = CurationConfig(bins=12, phase=PhaseConfig(method="time"))
"""A fast engine (time phase): the cases test reading and writing, the CLI runs use the learned phase."""
STATE, ACTION = "observation.state", "action"
CLASS_NAME = re.compile(r"\b[A-Z][A-Za-z]*(Error|Exception)\b|Traceback|--debug for the traceback")

Mutation = Callable[[Path], None]


@dataclass
class Outcome:
    refused: str | None
    warnings: list[str]


@dataclass
class Case:
    """``expect``: refuse | repair | ok | either (a random garble: a refusal or a faithful OUT)."""

    id: str
    mutate: Mutation
    expect: str
    match: str | None = None


# ------------------------------------------------------------------------------------------- mutations


def is_v21(root: Path) -> bool:
    return (root / "meta" / "episodes.jsonl").exists()


def data_files(root: Path) -> list[Path]:
    return sorted((root / "data").glob("*/*.parquet"))


def edit_tables(root: Path, fn: Callable[[pa.Table], pa.Table], which: slice | int | None = None) -> None:
    """Rewrite data files with ``fn(table)`` (all files, or ``which`` of them)."""
    paths = data_files(root)
    chosen = paths if which is None else paths[which] if isinstance(which, slice) else [paths[which]]
    for path in chosen:
        pq.write_table(fn(pq.read_table(path)), path)


def edit_all_rows(root: Path, fn: Callable[[pa.Table], pa.Table]) -> None:
    """``fn`` on all rows at once (v3.0: every data file's rows together, split back by the old counts)."""
    paths = data_files(root)
    tables = [pq.read_table(p) for p in paths]
    counts = [t.num_rows for t in tables]
    whole = fn(pa.concat_tables([t.replace_schema_metadata(None) for t in tables]))
    start = 0
    for path, table, n in zip(paths, tables, counts, strict=True):
        part = whole.slice(start, n)
        pq.write_table(part.replace_schema_metadata(table.schema.metadata), path)
        start += n


def set_column(table: pa.Table, name: str, values: pa.Array | list) -> pa.Table:
    arr = values if isinstance(values, pa.Array | pa.ChunkedArray) else pa.array(values)
    return table.set_column(table.column_names.index(name), name, arr)


def column(table: pa.Table, name: str) -> np.ndarray:
    col = table.column(name).combine_chunks()
    if pa.types.is_fixed_size_list(col.type) or pa.types.is_list(col.type):
        flat = col.flatten().to_numpy(zero_copy_only=False)
        return flat.reshape(len(col), -1)
    return col.to_numpy(zero_copy_only=False)


def vector_array(values: np.ndarray, like: pa.DataType | None = None) -> pa.Array:
    arr = pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), values.shape[1])
    return arr.cast(like) if like is not None else arr


def edit_json(root: Path, rel: str, fn: Callable[[object], object]) -> None:
    path = root / rel
    value = json.loads(path.read_text())
    result = fn(value)
    path.write_text(json.dumps(value if result is None else result, indent=4))


def edit_info(fn: Callable[[dict], object]) -> Mutation:
    """``fn`` edits the info dict in place (its return value is ignored)."""

    def edit(info: object) -> None:
        fn(info)

    return lambda root: edit_json(root, "meta/info.json", edit)


def edit_bytes(rel: str | None, fn: Callable[[bytes], bytes]) -> Mutation:
    """``fn`` on the bytes of ``rel`` (None: the first data file)."""

    def mutate(root: Path) -> None:
        path = data_files(root)[0] if rel is None else root / rel
        path.write_bytes(fn(path.read_bytes()))

    return mutate


def edit_jsonl(rel: str, fn: Callable[[list[str]], list[str]]) -> Mutation:
    def mutate(root: Path) -> None:
        path = root / rel
        path.write_text("".join(line + "\n" for line in fn(path.read_text().splitlines())))

    return mutate


def episodes_path(root: Path) -> Path:
    return next((root / "meta" / "episodes").glob("*/*.parquet"))


def edit_episode_table(fn: Callable[[pa.Table], pa.Table]) -> Mutation:
    def mutate(root: Path) -> None:
        path = episodes_path(root)
        pq.write_table(fn(pq.read_table(path)), path)

    return mutate


def edit_episode_column(name: str, fn: Callable[[list], list]) -> Mutation:
    return edit_episode_table(lambda t: set_column(t, name, pa.array(fn(t.column(name).to_pylist()))))


def both(*mutations: Mutation) -> Mutation:
    def mutate(root: Path) -> None:
        for m in mutations:
            m(root)

    return mutate


# ----------------------------------------------------------------------------------------------- runs


def copy_base(base: Path, tmp_path: Path, mutate: Mutation | None = None) -> Path:
    src = tmp_path / "in"
    shutil.copytree(base, src)
    if mutate is not None:
        mutate(src)
    return src


def curate_in_process(src: Path, out: Path, **kw) -> Outcome:
    """Validate then curate IN into OUT as ``pacer-curate IN OUT`` does; DatasetError is a refusal."""
    log: list[str] = []
    try:
        io.check_output_location(src, out, overwrite=kw.get("overwrite", False))
        warnings = validate_source(io.read_dataset(src), state_key=STATE, action_key=ACTION)
        curate_dataset(src, out, CONFIG, log=log.append, **kw)
    except io.DatasetError as err:
        return Outcome(str(err), [])
    return Outcome(None, warnings + [m for m in log if m.startswith("warning")])


def assert_clear_refusal(message: str, src: Path, out: Path) -> None:
    assert message and "\n" not in message, f"not one line: {message!r}"
    assert not CLASS_NAME.search(message), f"names an exception class: {message}"
    assert "; " in message, f"says no fix ('WHAT; FIX'): {message}"
    named = (str(src), str(src.resolve()), str(out), str(out.resolve()))
    assert any(p in message for p in named), f"names no file of IN or OUT: {message}"
    assert not out.exists(), f"a refusal left OUT behind: {message}"
    beside = [p.name for p in out.parent.iterdir() if p.name != src.name] if out.parent.exists() else []
    assert beside == [], f"a refusal left {beside} beside OUT"


def frames_by_episode(root: Path) -> dict[int, dict[str, np.ndarray]]:
    """Per episode, state and action in frame_index order, read straight from the parquet files."""
    table = pa.concat_tables(
        [pq.read_table(p).replace_schema_metadata(None) for p in sorted((root / "data").rglob("*.parquet"))],
        promote_options="default",
    )
    episode, frame = column(table, "episode_index"), column(table, "frame_index")
    state, action = column(table, STATE).astype(np.float64), column(table, ACTION).astype(np.float64)
    out = {}
    for e in np.unique(episode):
        rows = np.flatnonzero(episode == e)
        rows = rows[np.argsort(frame[rows], kind="stable")]
        out[int(e)] = {"frame": frame[rows], "state": state[rows], "action": action[rows]}
    return out


def assert_faithful_output(out: Path, expected: dict[int, dict[str, np.ndarray]]) -> None:
    """OUT opens with LeRobot (metadata and dataset) and holds exactly the expected frames per episode."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("test/integrity", root=out)  # loads LeRobotDatasetMetadata as ds.meta
    meta = ds.meta
    assert meta.total_episodes == len(expected)
    assert meta.total_frames == sum(len(v["frame"]) for v in expected.values())
    table = ds.hf_dataset.data.table
    assert len(ds) == table.num_rows == meta.total_frames
    np.testing.assert_array_equal(column(table, "index"), np.arange(table.num_rows))
    episode, frame = column(table, "episode_index"), column(table, "frame_index")
    state, action = column(table, STATE).astype(np.float64), column(table, ACTION).astype(np.float64)
    for e, want in expected.items():
        ep = meta.episodes[e]
        a, b = ep["dataset_from_index"], ep["dataset_to_index"]
        assert ep["episode_index"] == e and ep["length"] == b - a == len(want["frame"]), f"episode {e}"
        assert (episode[a:b] == e).all(), f"episode {e}: LeRobot's rows {a}:{b} hold other episodes"
        np.testing.assert_array_equal(frame[a:b], np.arange(b - a))
        np.testing.assert_array_equal(state[a:b], want["state"])
        np.testing.assert_array_equal(action[a:b], want["action"])
    item = ds[int(meta.episodes[len(expected) - 1]["dataset_from_index"])]
    assert int(item["episode_index"]) == len(expected) - 1 and int(item["frame_index"]) == 0
    for key in ("pacer.phase", "pacer.weight", "pacer.action"):
        assert key in meta.features and key in item


def run_case(base: Path, case: Case, tmp_path: Path) -> Outcome:
    """Mutate a copy of ``base``, curate it in-process and check the outcome against ``case.expect``."""
    src = copy_base(base, tmp_path, case.mutate)
    out = tmp_path / "outdir" / "out"
    out.parent.mkdir()
    outcome = curate_in_process(src, out)
    if outcome.refused is not None:
        assert case.expect in ("refuse", "either"), f"refused: {outcome.refused}"
        assert_clear_refusal(outcome.refused, src, out)
        if case.match and case.expect == "refuse":
            assert case.match in outcome.refused, outcome.refused
        return outcome
    assert case.expect in ("repair", "ok", "either"), f"accepted (warnings: {outcome.warnings})"
    assert_faithful_output(out, frames_by_episode(src))
    assert sorted(p.name for p in out.parent.iterdir()) == ["out"], "leftovers beside OUT"
    if case.expect == "repair":
        assert any(case.match in w for w in outcome.warnings), (case.match, outcome.warnings)
    if case.expect == "ok":
        read_warnings = [w for w in outcome.warnings if "trust w <" not in w]  # engine notes are fine
        assert read_warnings == [], read_warnings
    return outcome
