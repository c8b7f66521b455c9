"""Tiny LeRobot datasets for the CLI tests: v3.0 via ``LeRobotDataset.create``, v2.1 written by hand.

Demonstrations come from :func:`pacer_curate.synthetic.make_demos` (one reference path per task, planted
biased segments), shortened to 30-45 frames so that the real engine runs in a second or two.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

FAST = ["--phase-steps", "30", "--phase-pairs", "256", "--bins", "12", "--quiet"]
"""Engine options that keep a CLI test fast (the real engine, fewer ranking steps and bins)."""
VIDEO_KEY = "observation.images.cam"
IMAGE_KEY = "observation.images.wrist"


def demos_by_task(n_episodes: int, dim: int, tasks: int, seed: int) -> list[tuple[int, dict]]:
    """``(task_index, episode arrays)`` for ``n_episodes`` per task; each task follows its own path."""
    from pacer_curate.synthetic import make_demos

    out = []
    for task in range(tasks):
        d = make_demos(n_demos=n_episodes, dim=dim, frames=(30, 45), seed=seed + task, task_seed=task)
        for e in range(n_episodes):
            rows = d.episode_index == e
            out.append(
                (task, {"state": d.state[rows], "action": d.action[rows], "corrupted": d.corrupted[rows]})
            )
    return out


def make_dataset(
    root: Path,
    *,
    n_episodes: int = 4,
    dim: int = 2,
    tasks: int = 1,
    video: bool = False,
    image: bool = False,
    corrupted: bool = False,
    environment_state: bool = False,
    state_names: object = "flat",
    data_files_size_in_mb: float | None = None,
    video_files_size_in_mb: float | None = None,
    position_targets: bool = False,
    seed: int = 0,
) -> Path:
    """A LeRobot v3.0 dataset at ``root`` written with ``LeRobotDataset.create`` (``n_episodes`` per task);
    the actions are velocities of the state, or with ``position_targets`` the next state x + a / fps."""
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    names = {
        "flat": [f"x{i}" for i in range(dim)],
        "nested": {"motors": [f"x{i}" for i in range(dim)]},
        "none": None,
    }[state_names]
    features = {
        "observation.state": {"dtype": "float32", "shape": (dim,), "names": names},
        "action": {"dtype": "float32", "shape": (dim,), "names": [f"v{i}" for i in range(dim)]},
    }
    if environment_state:
        features["observation.environment_state"] = {"dtype": "float32", "shape": (dim,), "names": None}
    if corrupted:
        features["ground_truth.corrupted"] = {"dtype": "float32", "shape": (1,), "names": None}
    if video:
        features[VIDEO_KEY] = {
            "dtype": "video",
            "shape": (32, 32, 3),
            "names": ["height", "width", "channels"],
        }
    if image:  # LeRobot stores an image feature as encoded frames in the data files
        features[IMAGE_KEY] = {"dtype": "image", "shape": (8, 8, 3), "names": ["height", "width", "channels"]}
    ds = LeRobotDataset.create(
        repo_id="test/pacer_in",
        fps=30,
        features=features,
        root=root,
        use_videos=video,
        rgb_encoder=RGBEncoderConfig(vcodec="h264") if video else None,  # libsvtav1 crashes on tiny frames
        data_files_size_in_mb=data_files_size_in_mb,  # tiny: one data file per episode
        video_files_size_in_mb=video_files_size_in_mb,  # tiny: one video file per episode
    )
    rng = np.random.default_rng(seed)
    for task, ep in demos_by_task(n_episodes, dim, tasks, seed):
        action = ep["state"] + ep["action"] / 30 if position_targets else ep["action"]
        for t in range(len(ep["state"])):
            frame = {
                "observation.state": ep["state"][t].astype(np.float32),
                "action": action[t].astype(np.float32),
                "task": f"task {task}",
            }
            if environment_state:
                frame["observation.environment_state"] = ep["state"][t].astype(np.float32)
            if corrupted:
                frame["ground_truth.corrupted"] = np.array([float(ep["corrupted"][t])], dtype=np.float32)
            if video:
                frame[VIDEO_KEY] = rng.integers(0, 255, (32, 32, 3), dtype=np.uint8)
            if image:
                frame[IMAGE_KEY] = rng.integers(0, 255, (8, 8, 3), dtype=np.uint8)
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()
    return root


def write_v21_dataset(
    root: Path,
    *,
    n_episodes: int = 4,
    dim: int = 2,
    video: bool = False,
    image: bool = False,
    image_bytes: int = 192,
    seed: int = 0,
) -> Path:
    """A LeRobot v2.1 dataset written by hand in the v2.1 layout (per-episode parquet, meta/*.jsonl).

    With ``video`` the feature is declared and each episode gets a small dummy ``.mp4`` file (its bytes are
    only carried, never decoded). With ``image`` the data files hold an ``image`` feature as LeRobot stores
    one ({bytes, path} per frame; ``image_bytes`` random bytes, never decoded) and no statistics for it.
    """
    from lerobot.datasets.compute_stats import compute_episode_stats

    features = {
        "observation.state": {"dtype": "float32", "shape": [dim], "names": [f"x{i}" for i in range(dim)]},
        "action": {"dtype": "float32", "shape": [dim], "names": {"motors": [f"v{i}" for i in range(dim)]}},
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        "frame_index": {"dtype": "int64", "shape": [1], "names": None},
        "episode_index": {"dtype": "int64", "shape": [1], "names": None},
        "index": {"dtype": "int64", "shape": [1], "names": None},
        "task_index": {"dtype": "int64", "shape": [1], "names": None},
    }
    if image:
        features[IMAGE_KEY] = {"dtype": "image", "shape": [8, 8, 3], "names": ["height", "width", "channels"]}
    if video:
        features[VIDEO_KEY] = {
            "dtype": "video",
            "shape": [32, 32, 3],
            "names": ["height", "width", "channels"],
            "info": {"video.fps": 30, "video.codec": "h264", "video.height": 32, "video.width": 32},
        }
    (root / "meta").mkdir(parents=True)
    episodes, stats, index = [], [], 0
    rng = np.random.default_rng(seed)
    for ep_idx, (_, ep) in enumerate(demos_by_task(n_episodes, dim, 1, seed)):
        n = len(ep["state"])
        cols = {
            "observation.state": ep["state"].astype(np.float32),
            "action": ep["action"].astype(np.float32),
            "timestamp": (np.arange(n) / 30.0).astype(np.float32),
            "frame_index": np.arange(n, dtype=np.int64),
            "episode_index": np.full(n, ep_idx, dtype=np.int64),
            "index": np.arange(index, index + n, dtype=np.int64),
            "task_index": np.zeros(n, dtype=np.int64),
        }
        table = pa.table(
            {
                k: pa.FixedSizeListArray.from_arrays(pa.array(v.reshape(-1)), dim)
                if v.ndim == 2
                else pa.array(v)
                for k, v in cols.items()
            }
        )
        if image:
            frames = [
                {"bytes": bytes(rng.integers(0, 256, image_bytes, dtype=np.uint8)), "path": None}
                for _ in range(n)
            ]
            image_type = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
            table = table.add_column(2, IMAGE_KEY, pa.array(frames, type=image_type))
        path = root / f"data/chunk-000/episode_{ep_idx:06d}.parquet"
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, path)
        if video:
            mp4 = root / f"videos/chunk-000/{VIDEO_KEY}/episode_{ep_idx:06d}.mp4"
            mp4.parent.mkdir(parents=True, exist_ok=True)
            mp4.write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes([ep_idx]) * 64)
        numeric = dict(cols)
        ep_stats = compute_episode_stats(
            numeric, {k: {**features[k], "shape": tuple(features[k]["shape"])} for k in numeric}
        )
        stats.append(
            {
                "episode_index": ep_idx,
                "stats": {k: {s: np.asarray(v).tolist() for s, v in d.items()} for k, d in ep_stats.items()},
            }
        )
        episodes.append({"episode_index": ep_idx, "tasks": ["follow the path"], "length": n})
        index += n
    info = {
        "codebase_version": "v2.1",
        "robot_type": None,
        "total_episodes": len(episodes),
        "total_frames": index,
        "total_tasks": 1,
        "total_videos": len(episodes) if video else 0,
        "total_chunks": 1,
        "chunks_size": 1000,
        "fps": 30,
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "video_path": "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
        if video
        else None,
        "features": features,
    }
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    (root / "meta" / "episodes.jsonl").write_text("".join(json.dumps(e) + "\n" for e in episodes))
    (root / "meta" / "tasks.jsonl").write_text(
        json.dumps({"task_index": 0, "task": "follow the path"}) + "\n"
    )
    (root / "meta" / "episodes_stats.jsonl").write_text("".join(json.dumps(s) + "\n" for s in stats))
    return root


def tree_hash(root: Path) -> str:
    """sha256 of every file's relative path and bytes under ``root``."""
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def run_cli(args: list[str]) -> int:
    """Run ``pacer-curate ARGS`` in-process; returns the exit code."""
    from pacer_curate.cli import main

    try:
        main([str(a) for a in args])
    except SystemExit as exit_:
        return int(exit_.code or 0)
    return 0


def data_table(root: Path) -> pa.Table:
    """All data parquet files of a v3.0 dataset as one table (schema metadata dropped)."""
    tables = [
        pq.read_table(p).replace_schema_metadata(None) for p in sorted((root / "data").glob("*/*.parquet"))
    ]
    return pa.concat_tables(tables)


def curation_record(root: Path) -> dict:
    return json.loads((root / "meta" / "pacer" / "curation.json").read_text())
