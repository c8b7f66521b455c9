"""Fuzz suite of the input integrity (issue "Input integrity"): hundreds of mutated datasets, both layouts.

Each case mutates a copy of a base dataset (``conftest.bases``) - info.json, JSON lines, parquet bytes,
dtypes, shapes, structure, values, paths - and curates it in-process. The outcome must be a clear one-line
refusal or a faithful OUT that LeRobot reads back (``_integrity.run_case``). Random garbles are seeded.
"""

from __future__ import annotations

import json
from collections.abc import Callable

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from _integrity import (
    ACTION,
    STATE,
    Case,
    both,
    column,
    data_files,
    edit_all_rows,
    edit_bytes,
    edit_episode_column,
    edit_episode_table,
    edit_info,
    edit_json,
    edit_jsonl,
    edit_tables,
    episodes_path,
    is_v21,
    run_case,
    set_column,
    vector_array,
)

INFO = "meta/info.json"
MISSING = object()


# ------------------------------------------------------------------------------------------ info.json


def info_key(key: str, value: object) -> edit_info:
    def fn(info: dict) -> None:
        if value is MISSING:
            info.pop(key, None)
        else:
            info[key] = value

    return edit_info(fn)


def feature_key(name: str, key: str, value: object) -> edit_info:
    def fn(info: dict) -> None:
        if value is MISSING:
            info["features"][name].pop(key, None)
        else:
            info["features"][name][key] = value

    return edit_info(fn)


def features(fn) -> edit_info:
    return edit_info(lambda info: fn(info["features"]))


def replace_info(value: object):
    return lambda root: (root / INFO).write_text(json.dumps(value))


def info_cases() -> list[Case]:
    cases = [
        Case(
            f"info-truncated-{cut}", edit_bytes(INFO, lambda b, cut=cut: b[:cut]), "refuse", "not valid JSON"
        )
        for cut in (0, 1, 40, 200, -3)
    ]
    cases += [
        Case("info-bad-delimiter", edit_bytes(INFO, lambda b: b.replace(b'",', b'"', 1)), "refuse", "JSON"),
        Case("info-trailing-garbage", edit_bytes(INFO, lambda b: b + b"}}"), "refuse", "not valid JSON"),
        Case(
            "info-not-utf8",
            edit_bytes(INFO, lambda b: b.replace(b"observation.state", b"observation.st\x82te", 1)),
            "refuse",
            "not UTF-8",
        ),
        Case("info-utf16", edit_bytes(INFO, lambda b: b.decode().encode("utf-16")), "refuse", "UTF-8"),
        Case("info-a-list", lambda root: edit_json(root, INFO, lambda i: [i]), "refuse", "not an object"),
        Case("info-a-number", replace_info(3), "refuse", "not an object"),
        Case("info-empty", replace_info({}), "refuse", "codebase_version"),
        Case("info-no-version", info_key("codebase_version", MISSING), "refuse", "codebase_version"),
        Case("info-version-v9", info_key("codebase_version", "v9.9"), "refuse", "supported versions"),
        Case("info-version-number", info_key("codebase_version", 3.0), "refuse", "supported versions"),
        Case("info-version-long", info_key("codebase_version", "v" * 500), "refuse", "supported versions"),
        Case("info-no-features", info_key("features", MISSING), "refuse", "no 'features'"),
        Case("info-features-empty", info_key("features", {}), "refuse", "no 'features'"),
        Case("info-features-list", info_key("features", ["action"]), "refuse", "no 'features'"),
    ]
    fps_values = {"missing": MISSING, "text": "thirty", "zero": 0, "negative": -30, "bool": True}
    fps_values |= {"null": None, "nan": float("nan"), "inf": float("inf"), "string30": "30", "list": [30]}
    cases += [Case(f"fps-{k}", info_key("fps", v), "refuse", "fps") for k, v in fps_values.items()]
    cases += [Case("fps-60", info_key("fps", 60), "repair", "check fps")]
    chunk_values = {"zero": 0, "negative": -1, "string": "1000", "float": 2.5, "bool": True, "null": None}
    cases += [
        Case(f"chunks-{k}", info_key("chunks_size", v), "refuse", "chunks_size")
        for k, v in chunk_values.items()
    ]
    cases += [Case("chunks-missing", info_key("chunks_size", MISSING), "repair", "chunks_size is missing")]
    for key in ("data_files_size_in_mb", "video_files_size_in_mb"):
        for label, value in {"zero": 0, "text": "big", "negative": -5}.items():
            cases.append(Case(f"{key}-{label}", info_key(key, value), "repair", key))
    paths = {
        "unknown-field": "data/{foo}.parquet",
        "number": 5,
        "null": None,
        "empty": "",
        "positional": "{0}",
    }
    paths |= {"no-padding": "data/chunk-{chunk_index}/file-{file_index}.parquet", "bad-format": "data/{x:q}"}
    cases += [
        Case(f"data-path-{k}", info_key("data_path", v), "repair", "data_path") for k, v in paths.items()
    ]
    totals = {
        "episodes-99": ("total_episodes", 99),
        "episodes-text": ("total_episodes", "four"),
        "episodes-negative": ("total_episodes", -1),
        "episodes-missing": ("total_episodes", MISSING),
        "frames-zero": ("total_frames", 0),
        "frames-huge": ("total_frames", 10**12),
        "frames-missing": ("total_frames", MISSING),
        "frames-bool": ("total_frames", True),
        "tasks-7": ("total_tasks", 7),
        "tasks-null": ("total_tasks", None),
    }
    cases += [Case(f"total-{k}", info_key(key, v), "repair", key) for k, (key, v) in totals.items()]
    splits = {"text": "garbage", "too-many": {"train": "0:99"}, "letters": {"train": "a:b"}, "list": [1]}
    cases += [Case(f"splits-{k}", info_key("splits", v), "repair", "splits") for k, v in splits.items()]
    cases += [
        Case("state-shape-3", feature_key(STATE, "shape", [3]), "refuse", "declares shape [3]"),
        Case("action-shape-1", feature_key(ACTION, "shape", [1]), "refuse", "declares shape [1]"),
        Case("state-shape-2x1", feature_key(STATE, "shape", [2, 1]), "refuse", "nested"),
        Case("state-shape-text", feature_key(STATE, "shape", "2"), "refuse", "not a list of positive"),
        Case("state-shape-empty", feature_key(STATE, "shape", []), "refuse", "not a list of positive"),
        Case("state-shape-zero", feature_key(STATE, "shape", [0]), "refuse", "not a list of positive"),
        Case("state-shape-float", feature_key(STATE, "shape", [2.0]), "refuse", "not a list of positive"),
        Case("state-shape-negative", feature_key(STATE, "shape", [-2]), "refuse", "not a list of positive"),
        Case("state-shape-missing", feature_key(STATE, "shape", MISSING), "refuse", "not a list of positive"),
        Case("state-dtype-string", feature_key(STATE, "dtype", "string"), "refuse", "declares it string"),
        Case("state-dtype-int64", feature_key(STATE, "dtype", "int64"), "refuse", "declares it int64"),
        Case("state-dtype-bool", feature_key(STATE, "dtype", "bool"), "refuse", "declares it bool"),
        Case("state-dtype-missing", feature_key(STATE, "dtype", MISSING), "refuse", "has no dtype"),
        Case("state-dtype-number", feature_key(STATE, "dtype", 32), "refuse", "has no dtype"),
        Case("action-dtype-video", feature_key(ACTION, "dtype", "video"), "refuse", None),
        Case(
            "frame-index-dtype-float", feature_key("frame_index", "dtype", "float32"), "refuse", "frame_index"
        ),
        Case(
            "state-feature-text", features(lambda f: f.update({STATE: "float32"})), "refuse", "has no dtype"
        ),
        Case(
            "feature-declared-absent",
            features(
                lambda f: f.update({"observation.extra": {"dtype": "float32", "shape": [3], "names": None}})
            ),
            "refuse",
            "declares feature 'observation.extra'",
        ),
        Case("state-undeclared", features(lambda f: f.pop(STATE)), "refuse", "does not declare"),
        Case("action-undeclared", features(lambda f: f.pop(ACTION)), "refuse", "does not declare"),
        Case("frame-index-undeclared", features(lambda f: f.pop("frame_index")), "repair", "default feature"),
        Case("timestamp-undeclared", features(lambda f: f.pop("timestamp")), "repair", "default feature"),
        Case("state-names-garbled", feature_key(STATE, "names", 17), "ok"),
        Case("robot-type-number", info_key("robot_type", 5), "ok"),
        Case("unknown-info-key", info_key("pacer_future_field", {"x": 1}), "ok"),
    ]
    return cases


def v21_info_cases() -> list[Case]:
    video = {"dtype": "video", "shape": [8, 8, 3], "names": ["height", "width", "channels"]}
    return [
        Case(
            "v21-fps-zero-video",
            both(info_key("fps", 0), features(lambda f: f.update(cam=video))),
            "refuse",
            "fps",
        ),
        Case(
            "v21-video-path-bogus",
            both(features(lambda f: f.update(cam=video)), info_key("video_path", "videos/{nope}.mp4")),
            "refuse",
            "video_path",
        ),
        Case("v21-chunks-1", info_key("chunks_size", 1), "refuse", "is missing"),
    ]


def v30_info_cases() -> list[Case]:
    video = {"dtype": "video", "shape": [8, 8, 3], "names": ["height", "width", "channels"]}
    return [
        Case("v30-video-without-files", features(lambda f: f.update(cam=video)), "refuse", "video feature")
    ]


# ------------------------------------------------------------------------------------ column contents


def on_column(name: str, fn) -> callable:
    """``fn(numpy values) -> pa.Array`` for column ``name`` of every data file."""
    return lambda root: edit_tables(root, lambda t: set_column(t, name, fn(column(t, name), t)))


def on_episode_rows(e: int, name: str, fn) -> callable:
    """``fn(values of episode e's rows) -> new values`` for scalar or vector column ``name``."""

    def per_table(t: pa.Table) -> pa.Table:
        rows = np.flatnonzero(column(t, "episode_index") == e)
        if not rows.size:
            return t
        values = column(t, name).copy()
        values[rows] = fn(values[rows])
        kind = t.schema.field(name).type
        arr = vector_array(values, kind) if values.ndim == 2 else pa.array(values).cast(kind)
        return set_column(t, name, arr)

    return lambda root: edit_tables(root, per_table)


def first_row(name: str, fn) -> callable:
    """``fn`` applied to row 5 of every data file's column ``name`` (keeps the arrow type)."""

    def per_table(t: pa.Table) -> pa.Table:
        values = column(t, name).astype(np.float64 if column(t, name).dtype.kind == "f" else np.int64)
        values[5] = fn(values[5])
        kind = t.schema.field(name).type
        arr = vector_array(values, kind) if values.ndim == 2 else pa.array(values).cast(kind, safe=False)
        return set_column(t, name, arr)

    return lambda root: edit_tables(root, per_table)


def with_nulls(name: str) -> callable:
    def per_table(t: pa.Table) -> pa.Table:
        values = t.column(name).to_pylist()
        values[3] = None
        return set_column(t, name, pa.array(values, type=t.schema.field(name).type))

    return lambda root: edit_tables(root, per_table)


def variable_lists(name: str, ragged: bool = False) -> callable:
    def per_table(t: pa.Table) -> pa.Table:
        values = t.column(name).to_pylist()
        if ragged:
            values[2] = values[2][:-1]
        return set_column(t, name, pa.array(values, type=pa.list_(pa.float32())))

    return lambda root: edit_tables(root, per_table)


def column_cases() -> list[Case]:
    def text(values, t):
        return pa.array([str(v) for v in values.tolist()])

    cases = []
    for name in (STATE, ACTION):
        short = "state" if name == STATE else "action"
        cases += [
            Case(f"{short}-as-strings", on_column(name, text), "refuse", "holds string values"),
            Case(f"{short}-as-bools", on_column(name, lambda v, t: vector_array(v > 0)), "refuse", "bool"),
            Case(
                f"{short}-as-int",
                on_column(name, lambda v, t: vector_array(np.round(v).astype(np.int64))),
                "refuse",
                "holds int values",
            ),
            Case(
                f"{short}-as-float64", on_column(name, lambda v, t: vector_array(v.astype(np.float64))), "ok"
            ),
            Case(f"{short}-variable-lists", variable_lists(name), "ok"),
            Case(f"{short}-ragged", variable_lists(name, ragged=True), "refuse", "different lengths"),
            Case(
                f"{short}-width-3",
                on_column(name, lambda v, t: vector_array(np.hstack([v, v[:, :1]]))),
                "refuse",
                "3 values per frame",
            ),
            Case(
                f"{short}-nested",
                on_column(name, lambda v, t: pa.array(v[:, :, None].tolist())),
                "refuse",
                "nested",
            ),
            Case(f"{short}-nan", first_row(name, lambda r: r * np.nan), "refuse", "NaN/inf"),
            Case(f"{short}-inf", first_row(name, lambda r: r + np.inf), "refuse", "NaN/inf"),
            Case(f"{short}-null-row", with_nulls(name), "refuse", "null"),
            Case(f"{short}-scaled", on_episode_rows(1, name, lambda v: v * 2 + 1), "refuse", "corrupt"),
            Case(
                f"{short}-one-big-change",
                on_episode_rows(2, name, lambda v: v + (np.arange(len(v)) == 4)[:, None] * 50),
                "refuse",
                "corrupt",
            ),
            Case(f"{short}-shifted", on_episode_rows(0, name, lambda v: v + 0.01), "refuse", "corrupt"),
            Case(f"{short}-rounding-noise", on_episode_rows(1, name, lambda v: v * (1 + 1e-7)), "ok"),
            Case(
                f"{short}-dropped",
                lambda root, name=name: edit_tables(root, lambda t: t.drop_columns([name])),
                "refuse",
                "declares feature",
            ),
        ]
    for name in ("frame_index", "episode_index", "index", "task_index", "timestamp"):
        cases += [
            Case(f"{name}-as-strings", on_column(name, text), "refuse", f"'{name}'"),
            Case(f"{name}-null-row", with_nulls(name), "refuse", "null"),
            Case(
                f"{name}-dropped",
                lambda root, name=name: edit_tables(root, lambda t: t.drop_columns([name])),
                "refuse",
                f"no '{name}'",
            ),
        ]
    for name in ("frame_index", "episode_index", "index", "task_index"):
        cases += [
            Case(
                f"{name}-as-float",
                on_column(name, lambda v, t: pa.array(v.astype(np.float64))),
                "refuse",
                name,
            ),
            Case(f"{name}-as-bool", on_column(name, lambda v, t: pa.array(v > 0)), "refuse", name),
            Case(
                f"{name}-as-list", on_column(name, lambda v, t: pa.array(v[:, None].tolist())), "refuse", name
            ),
        ]
    cases += [
        Case(
            "timestamp-as-int",
            on_column("timestamp", lambda v, t: pa.array((v * 30).astype(np.int64))),
            "refuse",
            "timestamp",
        ),
        Case(
            "timestamp-as-float64", on_column("timestamp", lambda v, t: pa.array(v.astype(np.float64))), "ok"
        ),
        Case("frame-index-int32", on_column("frame_index", lambda v, t: pa.array(v.astype(np.int32))), "ok"),
        Case(
            "extra-undeclared-column",
            lambda root: edit_tables(root, lambda t: t.append_column("junk", pa.array(np.zeros(t.num_rows)))),
            "refuse",
            "does not declare",
        ),
        Case(
            "extra-declared-column",
            both(
                lambda root: edit_tables(
                    root, lambda t: t.append_column("reward", pa.array(np.zeros(t.num_rows, np.float32)))
                ),
                features(lambda f: f.update(reward={"dtype": "float32", "shape": [1], "names": None})),
            ),
            "ok",
        ),
    ]
    return cases


# ------------------------------------------------------------------------------------------ structure


def take_rows(fn) -> callable:
    """Rows of every data file in the order ``fn(table) -> indices``."""
    return lambda root: edit_tables(root, lambda t: t.take(pa.array(fn(t), pa.int64())))


def shuffled(seed: int) -> Callable[[pa.Table], pa.Table]:
    return lambda t: t.take(np.random.default_rng(seed).permutation(t.num_rows))


def across_files(fn: Callable[[pa.Table], pa.Table]) -> Callable:
    """``fn`` on all rows together (v3.0), or on each episode file (v2.1: one file per episode)."""
    return lambda root: (edit_tables if is_v21(root) else edit_all_rows)(root, fn)


def drop_stats(root) -> None:
    """Remove the stored per-episode statistics (v3.0: stats/* columns; v2.1: episodes_stats.jsonl)."""
    if is_v21(root):
        (root / "meta/episodes_stats.jsonl").unlink()
    else:
        edit_episode_table(lambda t: t.drop_columns([c for c in t.column_names if c.startswith("stats/")]))(
            root
        )


def structure_cases() -> list[Case]:
    def last_of_each_episode(t: pa.Table) -> np.ndarray:
        ep, fr = column(t, "episode_index"), column(t, "frame_index")
        last = np.array([fr[ep == e].max() for e in ep])
        return np.flatnonzero(fr != last)

    def middle_of_episode_1(t: pa.Table) -> np.ndarray:
        ep, fr = column(t, "episode_index"), column(t, "frame_index")
        rows = np.arange(t.num_rows)
        return rows[~((ep == ep[0]) & (fr == 7))]

    cases = [
        Case(
            f"rows-shuffled-{seed}",
            across_files(shuffled(seed)),
            "repair",
            "not in episode/frame_index order",
        )
        for seed in range(3)
    ]
    cases += [
        Case("rows-reversed", take_rows(lambda t: np.arange(t.num_rows)[::-1]), "repair", "not in episode"),
        Case(
            "rows-rolled", take_rows(lambda t: np.roll(np.arange(t.num_rows), 5)), "repair", "not in episode"
        ),
        Case(
            "rows-all-reversed",
            across_files(lambda t: t.take(np.arange(t.num_rows)[::-1])),
            "repair",
            "not in episode",
        ),
        Case(
            "frame-index-reversed",
            on_episode_rows(1, "frame_index", lambda v: v[::-1]),
            "refuse",
            "timestamp does not increase",
        ),
        Case(
            "frame-index-all-zero",
            on_column("frame_index", lambda v, t: pa.array(np.zeros_like(v))),
            "refuse",
            "frame_index 0",
        ),
        Case(
            "frame-index-plus-one",
            on_column("frame_index", lambda v, t: pa.array(v + 1)),
            "refuse",
            "starts at frame_index 1",
        ),
        Case(
            "frame-index-duplicate",
            on_episode_rows(2, "frame_index", lambda v: np.where(v == 3, 2, v)),
            "refuse",
            "frame_index 2",
        ),
        Case(
            "frame-index-swapped",
            on_episode_rows(1, "frame_index", lambda v: np.where(v == 3, 4, np.where(v == 4, 3, v))),
            "refuse",
            "timestamp",
        ),
        Case(
            "row-duplicated",
            take_rows(lambda t: np.append(np.arange(t.num_rows), 3)),
            "refuse",
            "frames with frame_index",
        ),
        Case("row-missing", take_rows(middle_of_episode_1), "refuse", "jumps from frame_index 6 to 8"),
        Case("last-frames-dropped", take_rows(last_of_each_episode), "refuse", "corrupt"),
        Case(
            "last-frames-dropped-no-stats",
            both(take_rows(last_of_each_episode), drop_stats),
            "repair",
            "length",
        ),
        Case(
            "index-all-zero", on_column("index", lambda v, t: pa.array(np.zeros_like(v))), "repair", "'index'"
        ),
        Case("index-offset", on_column("index", lambda v, t: pa.array(v + 100)), "repair", "'index'"),
        Case("index-reversed", on_column("index", lambda v, t: pa.array(v[::-1])), "repair", "'index'"),
        Case("episode-negative", on_episode_rows(0, "episode_index", lambda v: v - 1), "refuse", "-1"),
        Case("episode-renumbered", on_episode_rows(1, "episode_index", lambda v: v + 40), "refuse", None),
        Case("episodes-merged", on_episode_rows(1, "episode_index", lambda v: v - 1), "refuse", None),
        Case(
            "timestamp-all-zero",
            on_column("timestamp", lambda v, t: pa.array(np.zeros_like(v))),
            "refuse",
            "timestamp does not increase",
        ),
        Case("timestamp-nan", first_row("timestamp", lambda v: np.nan), "refuse", "timestamp"),
        Case(
            "timestamp-reversed",
            on_episode_rows(1, "timestamp", lambda v: v[::-1]),
            "refuse",
            "timestamp does not increase",
        ),
        Case(
            "timestamp-doubled", on_column("timestamp", lambda v, t: pa.array(v * 2)), "repair", "check fps"
        ),
        Case("timestamp-offset", on_column("timestamp", lambda v, t: pa.array(v + 5)), "ok"),
        Case(
            "task-index-unknown",
            on_episode_rows(1, "task_index", lambda v: v + 7),
            "refuse",
            "is not in meta/tasks",
        ),
        Case(
            "task-index-negative",
            on_episode_rows(0, "task_index", lambda v: v - 1),
            "refuse",
            "is not in meta/tasks",
        ),
        Case(
            "task-index-mixed",
            on_episode_rows(0, "task_index", lambda v: v + (np.arange(len(v)) % 2) * 9),
            "refuse",
            "task_index 9",
        ),
    ]
    return cases


# --------------------------------------------------------------------------------- v3.0 episode table


def episode_rows(fn) -> callable:
    return edit_episode_table(lambda t: t.take(pa.array(fn(t.num_rows), pa.int64())))


def copy_first_data_file(rel: str) -> callable:
    """Write the bytes of the first data file again at ``rel`` (a path inside the dataset)."""
    return lambda root: (root / rel).write_bytes(data_files(root)[0].read_bytes())


def add_empty_data_file(root) -> None:
    (root / "data/chunk-009").mkdir()
    pq.write_table(pq.read_table(data_files(root)[0]).slice(0, 0), root / "data/chunk-009/file-000.parquet")


def add_unused_task(root) -> None:
    path = root / "meta/tasks.parquet"
    tasks = pq.read_table(path)
    extra = pa.table({"task_index": [9], "task": ["unused"]}).select(tasks.column_names).cast(tasks.schema)
    pq.write_table(pa.concat_tables([tasks, extra]), path)


def v30_table_cases() -> list[Case]:
    def add_episode(length: int):
        def fn(t: pa.Table) -> pa.Table:
            row = t.slice(t.num_rows - 1, 1).to_pylist()[0]
            row |= {"episode_index": t.num_rows, "length": length}
            return pa.concat_tables([t, pa.Table.from_pylist([row], schema=t.schema)])

        return edit_episode_table(fn)

    def duplicate_with(tasks: list[str] | None):
        def fn(t: pa.Table) -> pa.Table:
            extra = t.slice(1, 1)
            if tasks is not None:
                extra = set_column(extra, "tasks", pa.array([tasks], type=t.schema.field("tasks").type))
            return pa.concat_tables([t, extra])

        return edit_episode_table(fn)

    def stats(name: str, fn):
        return edit_episode_column(name, fn)

    return [
        Case(
            "ep-length-plus-one",
            edit_episode_column("length", lambda v: [x + 1 for x in v]),
            "repair",
            "length",
        ),
        Case("ep-length-zero", edit_episode_column("length", lambda v: [0] * len(v)), "repair", "length"),
        Case(
            "ep-length-one-wrong",
            edit_episode_column("length", lambda v: v[:1] + [v[1] - 5] + v[2:]),
            "repair",
            "length",
        ),
        Case(
            "ep-length-strings",
            edit_episode_column("length", lambda v: [str(x) for x in v]),
            "repair",
            "length",
        ),
        Case(
            "ep-from-shifted",
            edit_episode_column("dataset_from_index", lambda v: [x + 3 for x in v]),
            "repair",
            "dataset_from_index",
        ),
        Case(
            "ep-to-zero",
            edit_episode_column("dataset_to_index", lambda v: [0] * len(v)),
            "repair",
            "dataset_to_index",
        ),
        Case(
            "ep-file-index-wrong",
            edit_episode_column("data/file_index", lambda v: [x + 5 for x in v]),
            "repair",
            "data/file_index",
        ),
        Case(
            "ep-chunk-index-negative",
            edit_episode_column("data/chunk_index", lambda v: [-1] * len(v)),
            "repair",
            "data/chunk_index",
        ),
        Case(
            "ep-length-dropped", edit_episode_table(lambda t: t.drop_columns(["length"])), "repair", "length"
        ),
        Case(
            "ep-meta-chunk-dropped",
            edit_episode_table(lambda t: t.drop_columns(["meta/episodes/chunk_index"])),
            "repair",
            "meta/episodes/chunk_index",
        ),
        Case("ep-rows-reversed", episode_rows(lambda n: np.arange(n)[::-1]), "ok"),
        Case(
            "ep-row-duplicated",
            episode_rows(lambda n: np.append(np.arange(n), 1)),
            "repair",
            "listed more than once",
        ),
        Case("ep-row-duplicated-other-length", duplicate_with(None), "repair", "listed more than once"),
        Case(
            "ep-row-duplicated-other-tasks", duplicate_with(["another task"]), "refuse", "different contents"
        ),
        Case("ep-row-dropped", episode_rows(lambda n: np.delete(np.arange(n), 1)), "refuse", "does not list"),
        Case("ep-last-row-dropped", episode_rows(lambda n: np.arange(n - 1)), "refuse", "does not list"),
        Case("ep-extra-episode", add_episode(30), "refuse", "has no frames of it"),
        Case("ep-extra-empty-episode", add_episode(0), "refuse", "zero frames"),
        Case(
            "ep-index-shifted",
            edit_episode_column("episode_index", lambda v: [x + 1 for x in v]),
            "refuse",
            None,
        ),
        Case(
            "ep-index-strings",
            edit_episode_column("episode_index", lambda v: [str(x) for x in v]),
            "refuse",
            "episode_index holds",
        ),
        Case(
            "ep-tasks-wrong",
            edit_episode_column("tasks", lambda v: [["nope"]] * len(v)),
            "repair",
            "tasks of episode",
        ),
        Case(
            "ep-tasks-dropped",
            edit_episode_table(lambda t: t.drop_columns(["tasks"])),
            "repair",
            "tasks of episode",
        ),
        Case(
            "ep-no-episode-index",
            edit_episode_table(lambda t: t.drop_columns(["episode_index"])),
            "refuse",
            "no episode_index",
        ),
        Case(
            "ep-stats-min-width",
            stats(f"stats/{ACTION}/min", lambda v: v[:1] + [v[1] + [0.0]] + v[2:]),
            "refuse",
            "has 3 values",
        ),
        Case(
            "ep-stats-max-wrong",
            stats(f"stats/{STATE}/max", lambda v: v[:2] + [[x + 1 for x in v[2]]] + v[3:]),
            "refuse",
            "corrupt",
        ),
        Case("ep-stats-mean-null", stats(f"stats/{STATE}/mean", lambda v: [None] * len(v)), "ok"),
        Case(
            "ep-stats-dropped",
            edit_episode_table(
                lambda t: t.drop_columns([c for c in t.column_names if c.startswith("stats/")])
            ),
            "ok",
        ),
        Case(
            "ep-file-truncated",
            lambda root: episodes_path(root).write_bytes(episodes_path(root).read_bytes()[:300]),
            "refuse",
            "not a readable parquet",
        ),
        Case(
            "ep-file-text",
            lambda root: episodes_path(root).write_text("episode_index,length\n0,3\n"),
            "refuse",
            "not a readable parquet",
        ),
        Case(
            "ep-folder-removed",
            lambda root: [p.unlink() for p in (root / "meta" / "episodes").rglob("*.parquet")],
            "refuse",
            "not finalized",
        ),
        Case(
            "tasks-removed",
            lambda root: (root / "meta" / "tasks.parquet").unlink(),
            "refuse",
            "tasks.parquet is missing",
        ),
        Case(
            "tasks-truncated",
            edit_bytes("meta/tasks.parquet", lambda b: b[: len(b) // 2]),
            "refuse",
            "not a readable parquet",
        ),
        Case(
            "tasks-duplicated",
            lambda root: pq.write_table(
                pa.concat_tables([pq.read_table(root / "meta/tasks.parquet")] * 2),
                root / "meta/tasks.parquet",
            ),
            "refuse",
            "appears twice",
        ),
        Case(
            "tasks-names-numbers",
            lambda root: pq.write_table(
                pa.table({"task_index": [0, 1], "task": [5, 6]}), root / "meta/tasks.parquet"
            ),
            "refuse",
            "task strings",
        ),
        Case("tasks-extra-unused", add_unused_task, "repair", "total_tasks"),
        Case(
            "stats-json-invalid",
            edit_bytes("meta/stats.json", lambda b: b[:50]),
            "refuse",
            "stats.json is not valid JSON",
        ),
        Case(
            "stats-json-strings",
            lambda root: edit_json(root, "meta/stats.json", lambda s: s[ACTION].update(min=["a", "b"])),
            "refuse",
            "not numbers",
        ),
        Case(
            "stats-json-list",
            lambda root: (root / "meta/stats.json").write_text("[1, 2]"),
            "refuse",
            "not a JSON object",
        ),
        Case("stats-json-removed", lambda root: (root / "meta/stats.json").unlink(), "ok"),
        Case(
            "data-file-stray-name",
            lambda root: data_files(root)[0].rename(data_files(root)[0].with_name("extra.parquet")),
            "refuse",
            "is not named",
        ),
        Case(
            "data-file-copied",
            copy_first_data_file("data/chunk-000/file-099.parquet"),
            "refuse",
            "frames with frame_index",
        ),
        Case("data-file-empty-extra", add_empty_data_file, "repair", "without frames"),
    ]


def v30multi_cases() -> list[Case]:
    def move_file(root):
        paths = data_files(root)
        (root / "data/chunk-001").mkdir()
        paths[1].rename(root / "data/chunk-001/file-000.parquet")

    return [
        Case(
            "multi-file-removed", lambda root: data_files(root)[2].unlink(), "refuse", "has no frames of it"
        ),
        Case("multi-file-moved", move_file, "repair", "not in episode/frame_index order"),
        Case(
            "multi-file-schema-differs",
            lambda root: edit_tables(root, lambda t: t.drop_columns(["timestamp"]), which=1),
            "refuse",
            "every data file needs the same columns",
        ),
        Case(
            "multi-file-type-differs",
            lambda root: edit_tables(
                root, lambda t: set_column(t, "index", pa.array(column(t, "index").astype(np.int32))), which=2
            ),
            "refuse",
            "same columns and types",
        ),
        Case(
            "multi-episode-split",
            lambda root: edit_all_rows(root, lambda t: t.take(np.roll(np.arange(t.num_rows), 7))),
            "repair",
            "not in episode",
        ),
    ]


# ------------------------------------------------------------------------------------- v2.1 metadata


def v21_cases() -> list[Case]:
    eps, tasks, stats = "meta/episodes.jsonl", "meta/tasks.jsonl", "meta/episodes_stats.jsonl"

    def line_edit(rel: str, k: int, fn):
        return edit_jsonl(rel, lambda lines: lines[:k] + [fn(lines[k])] + lines[k + 1 :])

    def field(rel: str, k: int, key: str, value):
        def fn(line: str) -> str:
            obj = json.loads(line)
            if value is MISSING:
                obj.pop(key)
            else:
                obj[key] = value
            return json.dumps(obj)

        return line_edit(rel, k, fn)

    def stats_value(k: int, feature: str, stat: str, fn):
        def edit(line: str) -> str:
            obj = json.loads(line)
            obj["stats"][feature][stat] = fn(obj["stats"][feature][stat])
            return json.dumps(obj)

        return line_edit(stats, k, edit)

    return [
        Case(
            "jsonl-line-duplicated",
            edit_jsonl(eps, lambda lines: lines + [lines[1]]),
            "repair",
            "listed more than once",
        ),
        Case(
            "jsonl-all-duplicated",
            edit_jsonl(eps, lambda lines: lines * 2),
            "repair",
            "listed more than once",
        ),
        Case(
            "jsonl-last-line-dropped",
            edit_jsonl(eps, lambda lines: lines[:-1]),
            "refuse",
            "is not listed in meta/episodes.jsonl",
        ),
        Case("jsonl-first-line-dropped", edit_jsonl(eps, lambda lines: lines[1:]), "refuse", "is not listed"),
        Case("jsonl-lines-shuffled", edit_jsonl(eps, lambda lines: lines[::-1]), "ok"),
        Case(
            "jsonl-blank-lines",
            edit_jsonl(eps, lambda lines: [x for line in lines for x in (line, "")]),
            "ok",
        ),
        Case("jsonl-line-cut", line_edit(eps, 1, lambda s: s[:20]), "refuse", "line 2 is not valid JSON"),
        Case(
            "jsonl-bad-delimiter",
            line_edit(eps, 2, lambda s: s.replace(",", "", 1)),
            "refuse",
            "line 3 is not valid JSON",
        ),
        Case(
            "jsonl-not-utf8",
            edit_bytes(eps, lambda b: b.replace(b"follow", b"f\x82llow", 1)),
            "refuse",
            "not UTF-8",
        ),
        Case("jsonl-line-a-list", line_edit(eps, 0, lambda s: "[1, 2]"), "refuse", "not a JSON object"),
        Case("jsonl-empty", edit_jsonl(eps, lambda lines: []), "refuse", "lists no episodes"),
        Case(
            "jsonl-lengths-wrong",
            edit_jsonl(eps, lambda lines: [json.dumps({**json.loads(x), "length": 5}) for x in lines]),
            "repair",
            "length",
        ),
        Case("jsonl-length-text", field(eps, 1, "length", "abc"), "repair", "length"),
        Case("jsonl-length-missing", field(eps, 2, "length", MISSING), "repair", "length"),
        Case("jsonl-index-text", field(eps, 1, "episode_index", "x"), "refuse", "not an integer"),
        Case("jsonl-index-negative", field(eps, 0, "episode_index", -1), "refuse", "not an integer"),
        Case("jsonl-index-bool", field(eps, 0, "episode_index", False), "refuse", "not an integer"),
        Case("jsonl-index-missing", field(eps, 0, "episode_index", MISSING), "refuse", "not an integer"),
        Case("jsonl-index-gap", field(eps, 3, "episode_index", 9), "refuse", None),
        Case(
            "jsonl-duplicate-differs",
            edit_jsonl(eps, lambda lines: lines + [lines[1].replace('"length"', '"x": 1, "length"')]),
            "refuse",
            "different contents",
        ),
        Case("jsonl-tasks-text", field(eps, 1, "tasks", "follow the path"), "repair", "tasks of episode"),
        Case("jsonl-tasks-missing", field(eps, 2, "tasks", MISSING), "repair", "tasks of episode"),
        Case("jsonl-tasks-wrong", field(eps, 0, "tasks", ["another"]), "repair", "tasks of episode"),
        Case("jsonl-removed", lambda root: (root / eps).unlink(), "refuse", "without meta/episodes.jsonl"),
        Case("tasks-line-cut", line_edit(tasks, 0, lambda s: s[:10]), "refuse", "not valid JSON"),
        Case("tasks-line-duplicated", edit_jsonl(tasks, lambda lines: lines * 2), "ok"),
        Case(
            "tasks-conflict",
            edit_jsonl(tasks, lambda lines: lines + ['{"task_index": 0, "task": "other"}']),
            "refuse",
            "another task",
        ),
        Case("tasks-removed", lambda root: (root / tasks).unlink(), "refuse", "without meta/tasks.jsonl"),
        Case("tasks-index-text", field(tasks, 0, "task_index", "0"), "refuse", "integer task_index"),
        Case("tasks-task-missing", field(tasks, 0, "task", MISSING), "refuse", "task string"),
        Case("tasks-index-5", field(tasks, 0, "task_index", 5), "refuse", "is not in meta/tasks.jsonl"),
        Case(
            "tasks-extra-line",
            edit_jsonl(tasks, lambda lines: lines + ['{"task_index": 1, "task": "spare"}']),
            "repair",
            "total_tasks",
        ),
        Case(
            "tasks-same-name-twice",
            edit_jsonl(tasks, lambda lines: lines + ['{"task_index": 1, "task": "follow the path"}']),
            "refuse",
            "appears twice",
        ),
        Case(
            "stats-line-cut", line_edit(stats, 1, lambda s: s[:30]), "refuse", "episodes_stats.jsonl line 2"
        ),
        Case("stats-removed", lambda root: (root / stats).unlink(), "ok"),
        Case(
            "stats-strings", stats_value(1, ACTION, "min", lambda v: ["a"] * len(v)), "refuse", "not numbers"
        ),
        Case(
            "stats-mean-wrong",
            stats_value(2, ACTION, "mean", lambda v: [x + 1 for x in v]),
            "refuse",
            "corrupt",
        ),
        Case("stats-min-width", stats_value(0, STATE, "min", lambda v: v + [0.0]), "refuse", None),
        Case(
            "stats-not-object",
            line_edit(stats, 0, lambda s: json.dumps({"episode_index": 0, "stats": [1]})),
            "refuse",
            "not a JSON object",
        ),
        Case(
            "rows-moved-between-files",
            lambda root: edit_all_rows(root, shuffled(0)),
            "refuse",
            "holds frames",
        ),
        Case("data-file-missing", lambda root: data_files(root)[1].unlink(), "refuse", "is missing"),
        Case(
            "data-file-orphan",
            copy_first_data_file("data/chunk-000/episode_000009.parquet"),
            "refuse",
            "is not listed",
        ),
        Case(
            "data-file-renamed",
            lambda root: data_files(root)[2].rename(root / "data/chunk-000/ep2.parquet"),
            "refuse",
            None,
        ),
        Case(
            "data-file-wrong-episode",
            lambda root: data_files(root)[1].write_bytes(data_files(root)[0].read_bytes()),
            "refuse",
            "lists this file as episode 1",
        ),
    ]


# ------------------------------------------------------------------------------------ parquet bytes


def flip_bytes(seed: int, count: int):
    def fn(data: bytes) -> bytes:
        rng = np.random.default_rng(seed)
        buf = bytearray(data)
        for pos in rng.integers(4, len(buf) - 8, size=count):
            buf[pos] ^= int(rng.integers(1, 256))
        return bytes(buf)

    return fn


def flip_page_bytes(seed: int, names: tuple[str, ...] = (STATE, ACTION)):
    """Flip one byte inside the column chunks of ``names`` (the data pages, not the footer)."""

    def mutate(root) -> None:
        path = data_files(root)[0]
        meta = pq.ParquetFile(path).metadata
        spans = []
        for g in range(meta.num_row_groups):
            for c in range(meta.num_columns):
                chunk = meta.row_group(g).column(c)
                if chunk.path_in_schema.split(".list")[0].split(".element")[0] in names:
                    start = chunk.dictionary_page_offset or chunk.data_page_offset
                    spans.append((start, start + chunk.total_compressed_size))
        rng = np.random.default_rng(seed)
        a, b = spans[int(rng.integers(len(spans)))]
        buf = bytearray(path.read_bytes())
        pos = int(rng.integers(a, b))
        buf[pos] ^= 1 << int(rng.integers(8))
        path.write_bytes(bytes(buf))

    return mutate


def garble_cases(rel: str | None = None, prefix: str = "data", seeds: int = 12) -> list[Case]:
    cases = [
        Case(f"{prefix}-garbled-{seed}", edit_bytes(rel, flip_bytes(seed, 1 + seed % 4)), "either")
        for seed in range(seeds)
    ]
    cases += [
        Case(
            f"{prefix}-truncated-{k}",
            edit_bytes(rel, lambda b, k=k: b[: len(b) * k // 10]),
            "refuse",
            "not a readable parquet",
        )
        for k in (0, 1, 5, 9)
    ]
    cases += [
        Case(f"{prefix}-cut-footer", edit_bytes(rel, lambda b: b[:-1]), "refuse", "not a readable parquet"),
        Case(
            f"{prefix}-text",
            edit_bytes(rel, lambda b: b"episode_index,frame_index\n0,0\n"),
            "refuse",
            "not a readable parquet",
        ),
    ]
    return cases


# ------------------------------------------------------------------------------------------- catalogue

PAGE_GARBLES = [Case(f"data-page-bit-{seed}", flip_page_bytes(seed), "either") for seed in range(12)]
COMMON = info_cases() + column_cases() + structure_cases() + garble_cases() + PAGE_GARBLES
CASES = (
    [
        ("v30", c)
        for c in COMMON
        + v30_info_cases()
        + v30_table_cases()
        + garble_cases("meta/episodes/chunk-000/file-000.parquet", "episodes", 6)
    ]
    + [
        ("v30multi", c)  # several data files and tasks: the structure, not every column type again
        for c in structure_cases() + v30multi_cases() + v30_table_cases()[:12] + garble_cases(seeds=6)
    ]
    + [("v21", c) for c in COMMON + v21_info_cases() + v21_cases()]
)


@pytest.mark.parametrize(("base", "case"), CASES, ids=[f"{b}-{c.id}" for b, c in CASES])
def test_mutated_dataset_is_refused_clearly_or_curated_faithfully(bases, base, case, tmp_path):
    run_case(bases[base], case, tmp_path)


def test_the_catalogue_is_large_and_its_ids_unique():
    ids = [f"{b}-{c.id}" for b, c in CASES]
    assert len(ids) == len(set(ids))
    assert len(ids) >= 300
    for base in ("v30", "v30multi", "v21"):
        kinds = {c.expect for b, c in CASES if b == base}
        assert {"refuse", "repair", "ok"} <= kinds, base
