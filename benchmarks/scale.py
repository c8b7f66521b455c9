"""Scale benchmark of the PACER engine: per-stage times, peak memory and the naive per-demo reference.

    python -m benchmarks.scale                 # the full grid (10k to 1M frames), writes docs/performance.md
    python -m benchmarks.scale --quick --out X # a smoke test in seconds (add --no-e2e to skip dataset I/O)
    python -m benchmarks.scale --case e2e:1000:1000:14:default   # one case (kind:demos:frames:dims:config)
    python -m benchmarks.scale --case startup:0:0:0    # only the start-up table (fresh pacer-curate runs)
    python -m benchmarks.scale --config default        # only the cases of one configuration

Each case runs in a fresh subprocess so that its peak RSS (``resource.getrusage(...).ru_maxrss``) is its
own. Every case names its configuration: ``paper`` (``CurationConfig.from_preset('paper')``, the paper's
math: learned phase, 96 bins, z = r / MAD, the phase-only LOO anchor) or ``default`` (``CurationConfig()``,
the project's default: the state-conditioned consensus of :mod:`pacer_curate.consensus`). ``arrays`` cases
curate synthetic arrays with :func:`pacer_curate.pipeline.curate` and, where asked (paper only), rerun the
ribbon, trust and repair stages with a naive per-demo leave-one-out loop on the same arrays, checking that
its weights are identical. ``e2e`` cases write a LeRobot v3.0 dataset (parquet in the v3.0 layout, written
directly) and time :func:`pacer_curate.curate_dataset` on it: read, curate, write. The ``startup`` case
times fresh processes: ``pacer-curate --help`` and ``pacer-curate IN OUT`` on a 36,000-frame dataset with
each preset (:data:`STARTUP`).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "performance.md"
RAW = ROOT / "benchmarks" / "results" / "scale.json"
"""The measurements behind DOC (``--render-only`` renders DOC from them again)."""
FPS = 30
IMAGE_KB, IMAGE_FILE_MB = 30, 100
"""The "images" case: 30 kB of (incompressible) image bytes per frame, about 1 GB at 36,000 frames, in data
files of about 100 MB (LeRobot's default ``data_files_size_in_mb``)."""


@dataclass(frozen=True)
class Case:
    kind: str  # "arrays" or "e2e"
    demos: int
    frames: int  # per demo
    dims: int
    naive: bool = False
    config: str = "paper"  # a preset of pacer_curate.config.PRESETS: "paper" or "default"
    jobs: int | None = None  # processes of the aligned consensus (None: every core, the library default)
    image_kb: int = (
        0  # "images" cases: an image column of this many kB per frame (dataset_io.STREAMED_DTYPES)
    )
    read_at_once: bool = False  # "images" cases: every column read into memory (no streaming), for comparison

    @property
    def total(self) -> int:
        return self.demos * self.frames

    @property
    def label(self) -> str:
        if self.kind == "startup":  # both presets (STARTUP)
            return "startup"
        jobs = "" if self.jobs is None else f":jobs{self.jobs}"
        images = f":images{self.image_kb}kB" if self.image_kb else ""
        return f"{self.kind}:{self.demos}:{self.frames}:{self.dims}:{self.config}{jobs}{images}"


FULL = [
    Case("arrays", 100, 100, 2, naive=True),
    Case("arrays", 100, 100, 14, naive=True),
    Case("arrays", 100, 1000, 14, naive=True),
    Case("arrays", 1000, 100, 14, naive=True),
    Case("arrays", 1000, 100, 2),
    Case("arrays", 1000, 100, 26),
    Case("arrays", 1000, 1000, 2),
    Case("arrays", 1000, 1000, 14),
    Case("arrays", 1000, 1000, 26),
    Case("arrays", 5000, 200, 14),
    Case("e2e", 1000, 100, 14),
    Case("e2e", 1000, 1000, 14),
    Case("e2e", 5000, 200, 14),
    Case("e2e", 200, 180, 14),
    Case("arrays", 1000, 100, 14, config="default"),
    Case("arrays", 1000, 1000, 14, config="default"),
    Case("arrays", 1000, 1000, 14, config="default", jobs=1),
    Case("arrays", 5000, 200, 14, config="default"),
    Case("e2e", 200, 180, 14, config="default"),
    Case("e2e", 1000, 1000, 14, config="default"),
    Case("e2e", 5000, 200, 14, config="default"),
    Case("images", 200, 180, 14, config="default", image_kb=IMAGE_KB),
    Case("startup", 0, 0, 0),
]
QUICK = [
    Case("arrays", 20, 40, 3, naive=True),
    Case("arrays", 20, 40, 3, config="default"),
    Case("e2e", 20, 40, 3),
    Case("images", 20, 40, 3, config="default", image_kb=1),
]
CONFIGS = {
    "paper": "`CurationConfig.from_preset('paper')`, the paper's math: learned phase, 96 bins, z = r / MAD, "
    "the phase-only LOO anchor whose statistics `pacer_curate.trust` computes",
    "default": "`CurationConfig()`, the project's default: phase `auto` (the learned phase when its quality "
    "report is ok), 96 bins, the state-conditioned anchor of `pacer_curate.consensus` "
    "aligned on the nearest frames of at most 32 other demos (`align='nearest'`, `align_max_demos=32`), "
    "the demo's own pace and trend (41 frames), evidence pooled over 5 frames, centred z with a dead zone "
    "of 2",
}
"""The configurations the cases name (``Case.config``), as the doc describes them."""


# ------------------------------------------------------------------------------------------------ data


def make_arrays(demos: int, frames: int, dims: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Synthetic demos of one task (vectorised, in blocks of demos): a shared path in R^dims followed at
    each demo's own pace (a smooth time warp), velocity commands with noise, and one planted biased segment
    per demo (as :mod:`pacer_curate.synthetic`, without its per-frame loop)."""
    from pacer_curate.synthetic import reference_path

    rng = np.random.default_rng(seed)
    n = demos * frames
    state, action = np.empty((n, dims)), np.empty((n, dims))
    corrupted = np.zeros(n, dtype=bool)
    warp = rng.uniform(-0.3, 0.3, demos)
    seg_len = rng.integers(8, 15, demos)
    seg_start = rng.integers(0, np.maximum(frames - seg_len, 1))
    direction = rng.normal(size=(demos, dims))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    u = np.arange(frames) / max(frames - 1, 1)
    per = max(1, 200_000 // frames)
    for c0 in range(0, demos, per):
        ids = np.arange(c0, min(demos, c0 + per))
        s = u[None, :] + warp[ids, None] * np.sin(np.pi * u)[None, :] / np.pi
        path = reference_path(s.ravel(), dims).reshape(ids.size, frames, dims)
        velocity = np.gradient(path, axis=1) * (frames - 1) / 10.0 if frames > 1 else np.zeros_like(path)
        speed = np.median(np.linalg.norm(velocity, axis=2)) + 1e-9
        t = np.arange(frames)[None, :]
        mask = (t >= seg_start[ids, None]) & (t < seg_start[ids, None] + seg_len[ids, None])
        bias = 1.5 * speed * mask[:, :, None] * direction[ids, None, :]
        rows = slice(c0 * frames, (c0 + ids.size) * frames)
        noise = 0.05 * speed * rng.normal(size=path.shape)
        action[rows] = (velocity + noise + bias).reshape(-1, dims)
        state[rows] = (path + 0.002 * rng.normal(size=path.shape)).reshape(-1, dims)
        corrupted[rows] = mask.ravel()
    episode = np.repeat(np.arange(demos), frames)
    return dict(
        state=state,
        action=action,
        episode=episode,
        frame=np.tile(np.arange(frames), demos),
        corrupted=corrupted,
    )


def write_dataset(
    root: Path, data: dict[str, np.ndarray], frames_per_file: int = 250_000, image_kb: int = 0
) -> Path:
    """A LeRobot v3.0 dataset at ``root``, parquet written directly in the v3.0 layout (no video); with
    ``image_kb``, an ``image`` feature of that many random kB per frame (as LeRobot stores images: a
    struct of PNG bytes and a path), in files of about ``IMAGE_FILE_MB``."""
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    state, action, episode, frame = data["state"], data["action"], data["episode"], data["frame"]
    n, dims = state.shape
    demos = int(episode.max()) + 1
    starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
    lengths = np.diff(np.r_[starts, n])
    vec = {"dtype": "float32", "shape": [dims], "names": [f"x{i}" for i in range(dims)]}
    scalar = {"dtype": "int64", "shape": [1], "names": None}
    features: dict[str, dict[str, Any]] = {
        "observation.state": vec,
        "action": {**vec, "names": [f"v{i}" for i in range(dims)]},
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        "frame_index": scalar,
        "episode_index": scalar,
        "index": scalar,
        "task_index": scalar,
    }
    if image_kb:
        features["observation.images.wrist"] = {
            "dtype": "image",
            "shape": [96, 96, 3],
            "names": ["height", "width", "channels"],
        }
        frames_per_file = max(1, IMAGE_FILE_MB * 1000 // image_kb)
    file_of, begin, files = np.zeros(demos, dtype=np.int64), 0, []
    for e in range(demos):  # whole episodes per file
        if starts[e] - begin >= frames_per_file:
            files.append((begin, int(starts[e])))
            begin = int(starts[e])
        file_of[e] = len(files)
    files.append((begin, n))
    for i, (a, b) in enumerate(files):

        def vector(x: np.ndarray, a: int = a, b: int = b) -> pa.Array:
            return pa.FixedSizeListArray.from_arrays(pa.array(x[a:b].astype(np.float32).ravel()), dims)

        columns = {"observation.state": vector(state), "action": vector(action)}
        if image_kb:  # seeded by the file, so the dataset is the same bytes every time
            size = image_kb * 1000
            raw = np.random.default_rng([0, i]).integers(0, 256, (b - a) * size, dtype=np.uint8)
            offsets = pa.array(np.arange(b - a + 1, dtype=np.int32) * size)
            png = pa.BinaryArray.from_buffers(
                pa.binary(), b - a, [None, offsets.buffers()[1], pa.py_buffer(raw)]
            )
            columns["observation.images.wrist"] = pa.StructArray.from_arrays(
                [png, pa.array([None] * (b - a), pa.string())], names=["bytes", "path"]
            )
        table = pa.table(
            {
                **columns,
                "timestamp": pa.array((frame[a:b] / FPS).astype(np.float32)),
                "frame_index": pa.array(frame[a:b].astype(np.int64)),
                "episode_index": pa.array(episode[a:b].astype(np.int64)),
                "index": pa.array(np.arange(a, b, dtype=np.int64)),
                "task_index": pa.array(np.zeros(b - a, dtype=np.int64)),
            }
        )
        path = root / f"data/chunk-000/file-{i:03d}.parquet"
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, path, row_group_size=max(int(lengths.max()), 1))
    episodes = pa.table(
        {
            "episode_index": pa.array(np.arange(demos, dtype=np.int64)),
            "tasks": pa.array([["follow the path"]] * demos),
            "length": pa.array(lengths.astype(np.int64)),
            "data/chunk_index": pa.array(np.zeros(demos, dtype=np.int64)),
            "data/file_index": pa.array(file_of),
            "dataset_from_index": pa.array(starts.astype(np.int64)),
            "dataset_to_index": pa.array((starts + lengths).astype(np.int64)),
            "meta/episodes/chunk_index": pa.array(np.zeros(demos, dtype=np.int64)),
            "meta/episodes/file_index": pa.array(np.zeros(demos, dtype=np.int64)),
        }
    )
    (root / "meta/episodes/chunk-000").mkdir(parents=True, exist_ok=True)
    pq.write_table(episodes, root / "meta/episodes/chunk-000/file-000.parquet")
    tasks = pd.DataFrame({"task_index": [0]}, index=pd.Index(["follow the path"], name="task"))
    pq.write_table(pa.Table.from_pandas(tasks), root / "meta/tasks.parquet")
    info = {
        "codebase_version": "v3.0",
        "robot_type": None,
        "total_episodes": demos,
        "total_frames": n,
        "total_tasks": 1,
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": FPS,
        "splits": {"train": f"0:{demos}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": None,
        "features": {k: {**ft, "fps": FPS} for k, ft in features.items()},
    }
    (root / "meta/info.json").write_text(json.dumps(info, indent=4))
    return root


# ----------------------------------------------------------------------------------------- the reference


def naive_loo_statistics(action: np.ndarray, bin_index: np.ndarray, episode: np.ndarray, bins: int):
    """The per-demo reference of Sec. 3.4: for each bin and each demo in it, mask the demo out and compute
    median, residual norms and MAD of the rest (O(demos x frames x dims) per bin)."""
    from pacer_curate.stats import MAD_SCALE, bin_rows
    from pacer_curate.trust import LooStats

    stats = LooStats.empty(*action.shape)
    for _, rows in bin_rows(bin_index, bins):
        a, e = action[rows], episode[rows]
        demos = np.unique(e)
        for i in demos:
            mine, others = rows[e == i], e != i
            if not others.any():
                continue
            anchor = np.median(a[others], axis=0)
            r = np.linalg.norm(a[others] - anchor, axis=1)
            med = np.median(r)
            stats.anchor[mine] = anchor
            stats.median_residual[mine] = med
            stats.mad[mine] = MAD_SCALE * np.median(np.abs(r - med))
            stats.support[mine] = demos.size - 1
    return stats


# ------------------------------------------------------------------------------------------------ worker


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def _peak_workers_mb() -> float:
    """The largest peak RSS of this process's finished children (the forked workers of ``--jobs``)."""
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0


def _config(quick: bool, name: str = "paper"):
    """The case's configuration: the preset ``name`` (:data:`CONFIGS`); ``quick``: 12 bins and the time
    phase (no learned phase)."""
    from pacer_curate.config import CurationConfig

    quick_overrides = {"bins": 12, "phase": {"method": "time"}} if quick else {}
    return CurationConfig.from_preset(name, **quick_overrides)


def _imports(quick: bool, config: str = "default") -> float:
    """Import what a curation of the configuration ``config`` imports, and nothing more, so that the stage
    times measure work, not imports, and ``rss_imports_mb`` is the floor a curation process really has:
    the engine and the dataset I/O (:data:`CURATION_MODULES`), the tiny learned phase (it imports
    threadpoolctl and tqdm lazily) where the configuration's phase is learned, and ``scipy.ndimage`` where
    its consensus takes running medians (``consensus.window_median``; a small case, under
    ``_RANK_FILTER_ELEMENTS`` values, does not import it). Returns the import time.

    A curation imports neither torch, LeRobot, ``datasets`` nor ``sklearn.metrics``
    (``tests/engine/test_performance.py`` checks this of the modules imported here)."""
    import importlib

    t0 = time.perf_counter()
    for name in CURATION_MODULES:
        importlib.import_module(name)
    from pacer_curate.consensus import uses_consensus

    cfg = _config(quick, config)
    if cfg.phase.method in ("learned", "auto"):  # what the first training step imports lazily
        from pacer_curate.config import PhaseConfig
        from pacer_curate.phase import estimate_phase

        estimate_phase(np.zeros((8, 2)), np.repeat([0, 1], 4), PhaseConfig(steps=2, pairs_per_step=4), 0)
    if uses_consensus(cfg) and max(cfg.pace_window, cfg.detrend_window, cfg.z_window) > 1:
        import scipy.ndimage  # noqa: F401  (consensus.window_median imports it lazily)
    return time.perf_counter() - t0


CURATION_MODULES = (
    "pacer_curate.pipeline",
    "pacer_curate.curation",
    "pacer_curate.dataset_io",
    "pacer_curate.metrics",
    "pacer_curate.hub",
    "pacer_curate.validate",  # imported lazily by curation and dataset_io
    "pacer_curate.videos",
)
"""The modules of a ``pacer-curate IN OUT`` run that :func:`_imports` imports before the timed call."""
NOT_IMPORTED = ("torch", "lerobot", "datasets", "sklearn.metrics")
"""Modules a curation no longer imports (``tests/engine/test_performance.py``)."""


def _count_exact_residuals() -> list[int]:
    """Count the candidate pairs whose exact LOO residual the trust kernel forms (a counting wrapper)."""
    from pacer_curate import trust

    formed: list[int] = []
    select = trust._select_pair

    def counting(ranges, ids, *args):
        formed.append(sum(int((stop - start).sum()) for start, stop in ranges))
        return select(ranges, ids, *args)

    trust._select_pair = counting
    return formed


def run_arrays(case: Case, quick: bool) -> dict:
    imports = _imports(quick, case.config)
    from pacer_curate import pipeline

    base = _peak_rss_mb()
    data = make_arrays(case.demos, case.frames, case.dims)
    cfg = _config(quick, case.config)
    formed = _count_exact_residuals()
    t0 = time.perf_counter()
    res = pipeline.curate(
        data["state"], data["action"], data["episode"], cfg, frame_index=data["frame"], jobs=case.jobs
    )
    total = time.perf_counter() - t0
    out = dict(timings=res.timings, total=total, rss_mb=_peak_rss_mb(), rss_imports_mb=base, imports=imports)
    out["rss_workers_mb"] = _peak_workers_mb()
    pairs = sum(
        np.unique(data["episode"][res.bin == b]).size * int(np.sum(res.bin == b)) for b in range(cfg.bins)
    )
    out["exact_share"] = sum(formed) / max(pairs, 1)  # exact residuals formed / (demos x frames) pairs
    if case.naive:
        calls: list[int] = []

        def naive(*args):
            calls.append(1)
            return naive_loo_statistics(*args)

        ref = pipeline.curate(
            data["state"],
            data["action"],
            data["episode"],
            cfg,
            frame_index=data["frame"],
            loo_statistics=naive,
        )
        out["naive"] = dict(
            timings=ref.timings,
            called=bool(calls),
            weights_identical=bool(np.array_equal(ref.weight, res.weight)),
            targets_identical=bool(np.array_equal(ref.target, res.target)),
        )
    return out


def _rss_now_mb() -> tuple[float, float]:
    """(current RSS, peak RSS) in MB from /proc/self/status (Linux)."""
    values = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(("VmRSS:", "VmHWM:")):
            key, value = line.split(":")
            values[key] = int(value.split()[0]) / 1024.0
    return values.get("VmRSS", 0.0), values.get("VmHWM", 0.0)


TRACED = {
    "pacer_curate.dataset_io": ["read_dataset", "write_curated"],
    "pacer_curate.pipeline": [
        "estimate_phase_report",
        "compute_ribbon",
        "curate_consensus",
        "choose_tangent",
        "_repair",
        "ema_smooth",
    ],
    "pacer_curate.trust": ["loo_statistics"],
}
"""Functions whose RSS before / peak during / after an end-to-end run records (the memory table); each is
looked up in its module when called, so wrapping the module's name traces every call
(``tests/engine/test_performance.py`` checks that the names exist)."""


def _trace_memory() -> list[dict]:
    """Wrap the stage functions of :data:`TRACED` so that each call logs RSS before, after and the peak."""
    import importlib

    log: list[dict] = []

    def wrap(fn, name: str):
        def traced(*args, **kwargs):
            before, _ = _rss_now_mb()
            result = fn(*args, **kwargs)
            after, peak = _rss_now_mb()
            log.append(dict(stage=name, before=before, after=after, peak=peak))
            return result

        return traced

    for module_name, names in TRACED.items():
        module = importlib.import_module(module_name)
        for name in names:
            if hasattr(module, name):
                setattr(module, name, wrap(getattr(module, name), name))
    return log


def run_e2e(case: Case, quick: bool, data_dir: Path) -> dict:
    import pacer_curate

    imports = _imports(quick, case.config)
    base = _peak_rss_mb()
    memory = _trace_memory()
    t0 = time.perf_counter()
    report = pacer_curate.curate_dataset(
        data_dir / "in", data_dir / "out", _config(quick, case.config), overwrite=True
    )
    total = time.perf_counter() - t0
    record = getattr(report, "record", report)
    return dict(
        timings=record["timings_s"],
        total=total,
        rss_mb=_peak_rss_mb(),
        rss_imports_mb=base,
        rss_workers_mb=_peak_workers_mb(),
        imports=imports,
        memory=memory,
    )


STARTUP_DATA = (200, 180, 14)
"""(demos, frames per demo, dims) of the dataset that the start-up case curates: 36,000 frames."""


def _curation_command(config: str) -> str:
    """The command line of a ``pacer-curate IN OUT`` run of the preset ``config``, as markdown."""
    preset = "" if config == "default" else f" --preset {config}"
    return f"`pacer-curate IN OUT --overwrite --quiet{preset}`"


def _curation_name(config: str) -> str:
    """The :data:`STARTUP` entry of a fresh ``pacer-curate IN OUT`` process of the preset ``config``."""
    demos, frames, dims = STARTUP_DATA
    return f"{_curation_command(config)} ({demos * frames:,} frames, {dims}-D)"


_CLI = [sys.executable, "-m", "pacer_curate.cli"]
STARTUP = {
    "`pacer-curate --help`": [*_CLI, "--help"],
    _curation_name("default"): [*_CLI, "IN", "OUT", "--overwrite", "--quiet"],
    _curation_name("paper"): [*_CLI, "IN", "OUT", "--overwrite", "--quiet", "--preset", "paper"],
}
"""Fresh processes timed without and with a bytecode cache: the CLI's help, and a whole curation of the
:data:`STARTUP_DATA` dataset (``IN`` and ``OUT`` stand for its folders) with each preset, imports included."""


def run_startup(quick: bool) -> dict:
    """Wall time of each :data:`STARTUP` command in a fresh process, without a bytecode cache (as this
    environment runs, ``PYTHONDONTWRITEBYTECODE=1``) and with one (a temporary ``PYTHONPYCACHEPREFIX``,
    filled by one untimed run): the best of 3 each (of 1 with ``quick``). The curations read a dataset of
    :data:`STARTUP_DATA` (:func:`make_arrays`, :func:`write_dataset`) built once in a temporary folder, and
    each writes OUT anew (OUT is removed before every run, so every run does the same work)."""
    import shutil

    out: dict = {}
    repeats = 1 if quick else 3
    with tempfile.TemporaryDirectory(prefix="pacer-startup-") as tmp:
        data_in, data_out = Path(tmp) / "in", Path(tmp) / "out"
        write_dataset(data_in, make_arrays(*STARTUP_DATA))
        for name, template in STARTUP.items():
            cmd = [{"IN": str(data_in), "OUT": str(data_out)}.get(arg, arg) for arg in template]
            for cached in (False, True):
                env = {**os.environ, "HF_HUB_OFFLINE": "1", "PYTHONPYCACHEPREFIX": f"{tmp}/cache"}
                env.pop("PYTHONDONTWRITEBYTECODE", None)
                if not cached:  # an empty cache that stays empty: every module compiled from source
                    env.update(PYTHONPYCACHEPREFIX=f"{tmp}/empty", PYTHONDONTWRITEBYTECODE="1")
                runs = []
                for k in range(repeats + cached):
                    shutil.rmtree(data_out, ignore_errors=True)
                    t0 = time.perf_counter()
                    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
                    wall = time.perf_counter() - t0
                    if proc.returncode:
                        tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
                        raise RuntimeError(f"{name} failed (exit {proc.returncode}): " + " | ".join(tail))
                    if not (cached and k == 0):  # the first cached run writes the cache
                        runs.append(wall)
                out.setdefault(name, {})["cached" if cached else "uncached"] = min(runs)
    demos, frames, dims = STARTUP_DATA
    return dict(
        startup=out,
        best_of=repeats,
        dataset=dict(demos=demos, frames=frames, dims=dims),
        total=0.0,
        rss_mb=0.0,
        rss_imports_mb=0.0,
        timings={},
    )


def worker(case: Case, quick: bool, data_dir: Path | None) -> None:
    result: dict = {}
    if case.kind == "arrays":
        result = run_arrays(case, quick)
    elif data_dir is None:
        raise ValueError(f"case {case.kind!r} needs a data directory")
    elif case.kind == "build":
        arrays = make_arrays(case.demos, case.frames, case.dims)
        write_dataset(data_dir / "in", arrays, image_kb=case.image_kb)
    else:
        if case.read_at_once:  # as before streaming: the image column read with the rest
            from pacer_curate import dataset_io

            dataset_io.STREAMED_DTYPES = ()
        result = run_e2e(case, quick, data_dir)
    print("RESULT " + json.dumps(result), flush=True)


# ------------------------------------------------------------------------------------------------ driver


def _spawn(case: Case, quick: bool, data_dir: Path | None, timeout: float) -> dict:
    cmd = [sys.executable, "-m", "benchmarks.scale", "--worker", json.dumps(asdict(case))]
    cmd += ["--quick"] if quick else []
    cmd += ["--data", str(data_dir)] if data_dir else []
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1"}
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)
    lines = [line for line in proc.stdout.splitlines() if line.startswith("RESULT ")]
    if proc.returncode or not lines:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
        raise RuntimeError(f"case {case.label} failed (exit {proc.returncode}): " + " | ".join(tail))
    return json.loads(lines[-1][len("RESULT ") :])


def run_case(case: Case, quick: bool, timeout: float) -> dict:
    if case.kind == "startup":
        return run_startup(quick)
    if case.kind == "arrays":
        return _spawn(case, quick, None, timeout)
    with tempfile.TemporaryDirectory(prefix="pacer-bench-") as tmp:
        build = Case("build", case.demos, case.frames, case.dims, image_kb=case.image_kb)
        _spawn(build, quick, Path(tmp), timeout)
        if case.kind != "images":
            return _spawn(case, quick, Path(tmp), timeout)
        # the same dataset streamed and read at once, each in a fresh process
        result = _spawn(case, quick, Path(tmp), timeout)
        in_mb = sum(p.stat().st_size for p in (Path(tmp) / "in" / "data").rglob("*.parquet")) / 1e6
        eager = _spawn(replace(case, read_at_once=True), quick, Path(tmp), timeout)
        return {**result, "read_at_once": eager, "in_data_mb": in_mb}


def _stage(timings: dict, *names: str) -> float:
    return float(sum(timings.get(n, 0.0) for n in names))


def _fmt_s(x: float) -> str:
    return f"{x:.2f}" if x < 10 else f"{x:.1f}"


def _rows(results: list[tuple[Case, dict]], kind: str):
    """(case, result, stage timings) of the cases of one kind, in run order."""
    return [(case, r, r["timings"]) for case, r in results if case.kind == kind]


def _header(*columns: str, text: int = 1) -> list[str]:
    """A markdown table header: the first ``text`` columns left-aligned, the others right-aligned."""
    marks = ["---"] * text + ["---:"] * (len(columns) - text)
    return ["| " + " | ".join(columns) + " |", "|" + "|".join(marks) + "|"]


def _size(case: Case, r: dict) -> str:
    """The cells shared by both tables: config, frames, demos x frames, dims."""
    jobs = "" if case.jobs is None else f", `--jobs {case.jobs}`"
    return f"| {case.config}{jobs} | {case.total:,} | {case.demos} x {case.frames} | {case.dims} "


def _speed(case: Case, r: dict) -> str:
    """frames/s and peak RSS (imports' share; a forked worker's peak where the run forked one)."""
    workers = f"; worker {r['rss_workers_mb']:,.0f}" if r.get("rss_workers_mb") else ""
    return f"| {case.total / r['total']:,.0f} | {r['rss_mb']:,.0f} ({r['rss_imports_mb']:,.0f}){workers} "


def render(
    results: list[tuple[Case, dict]],
    command: str,
    machine: str,
    quick: bool,
    load: tuple[tuple[float, ...], tuple[float, ...]] | None = None,
    when: str | None = None,
) -> str:
    """The markdown of docs/performance.md from the measured cases (static sections included); ``when``:
    the time of the measurement (default now)."""
    when = when or datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    loaded = " The box is shared, so times are upper bounds."
    if load:
        before, after = (", ".join(f"{x:.2f}" for x in avg) for avg in load)
        loaded = (
            f" Load average (1, 5, 15 min) {before} before the run and {after} after it, on "
            f"{os.cpu_count()} cores: other jobs shared the box, so times are upper bounds."
        )
    head = (
        f"All figures on this page: `{command}` on {machine}, {when}"
        f"{' (--quick smoke test, not a measurement)' if quick else ''}. Each case ran in a fresh "
        "subprocess; peak RSS is that process's `ru_maxrss` (the imports' share in brackets: what a curation "
        "imports, `benchmarks.scale._imports`: Python, numpy, pandas, pyarrow, the engine and its dataset "
        "I/O, scipy.ndimage for `default`'s running medians; after `worker`, the largest peak of the "
        "processes it forked for the aligned consensus, which counts the parent's pages a worker reads: they "
        f"are shared, not copied).{loaded}"
    )
    configs = sorted({case.config for case, _ in results}, key=list(CONFIGS).index)
    lines = ["# Performance and scale", "", head, "", "Configurations (the `config` column):", ""]
    lines += [f"* `{name}`: {CONFIGS[name]}." for name in configs]
    lines += ["", "## Engine on arrays", ""]
    lines += [
        "`pacer_curate.pipeline.curate` on synthetic arrays (one task). Times in seconds; for `default`, "
        "`trust` includes the consensus of `pacer_curate.consensus`.",
        "",
        *_header(
            "config", "frames", "demos x frames", "dims", "phase", "ribbon", "trust", "repair", "total",
            "frames/s", "peak RSS MB", "exact residuals formed", "naive ribbon+trust+repair", "speed-up",
            "weights identical",
        ),
    ]  # fmt: skip
    for case, r, t in _rows(results, "arrays"):
        naive = r.get("naive")
        fast = _stage(t, "ribbon", "trust", "repair")
        cells = ["", "", "n/a"]
        if naive:
            slow = _stage(naive["timings"], "ribbon", "trust", "repair")
            ok = naive["called"] and naive["weights_identical"] and naive["targets_identical"]
            cells = [_fmt_s(slow), f"{slow / fast:.0f}x", "yes" if ok else "**NO**"]
        lines.append(
            _size(case, r) + f"| {_fmt_s(t['phase'])} | {_fmt_s(t['ribbon'])} | {_fmt_s(t['trust'])} "
            f"| {_fmt_s(t['repair'])} | {_fmt_s(r['total'])} " + _speed(case, r)
            + f"| {100 * r.get('exact_share', float('nan')):.1f}% | " + " | ".join(cells) + " |"
        )  # fmt: skip
    lines += [
        "",
        "The naive reference reruns the same pipeline on the same arrays with the per-demo loop "
        "(`benchmarks.scale.naive_loo_statistics`: mask the demo out of its bin, `np.median`, "
        "`np.linalg.norm`, `np.median` again) in place of `pacer_curate.trust.loo_statistics`; "
        "'identical' means `np.array_equal` on every weight and target. 'Exact residuals formed' is the "
        "share of the demos x frames pairs (summed over bins) whose LOO residual the kernel computes "
        "(for `default`, of the 1-D residual spreads of the consensus); the rest are only counted (see "
        "below).",
        "",
        "## End to end: LeRobot dataset in, curated LeRobot dataset out",
        "",
        "`pacer_curate.curate_dataset` on a LeRobot v3.0 dataset on local disk (float32 state and action, "
        "no video), written with `benchmarks.scale.write_dataset`; `read` includes the checks, `write` the "
        "data files, per-episode and global stats and metadata. Times in seconds.",
        "",
        *_header(
            "config", "frames", "demos x frames", "dims", "read", "phase", "ribbon", "trust", "repair",
            "write", "total", "frames/s", "peak RSS MB", "imports (not in total)",
        ),
    ]  # fmt: skip
    for case, r, t in _rows(results, "e2e"):
        stages = ("read", "phase", "ribbon", "trust", "repair", "write")
        lines.append(
            _size(case, r) + "".join(f"| {_fmt_s(t.get(k, 0))} " for k in stages)
            + f"| {_fmt_s(r['total'])} " + _speed(case, r) + f"| {_fmt_s(r.get('imports', 0))} |"
        )  # fmt: skip
    lines += [
        "",
        "`total` is the `curate_dataset` call (it includes the input fingerprint and the run record, which "
        "the stage columns do not); `imports` is the one-off import of the modules a curation uses "
        "(`benchmarks.scale._imports`: the engine, the dataset I/O, numpy, pandas, pyarrow, scipy.ndimage "
        "for `default`; no torch, LeRobot or datasets), which a fresh process pays on top; the start-up "
        "table below times whole fresh `pacer-curate IN OUT` processes.",
    ]
    for name in configs:
        lines += memory_table(results, name)
    lines += images_table(results)
    lines += startup_table(results)
    static = STATIC.replace("@IMPORTS_FLOOR@", _imports_floor(results))
    lines += ["", "## Acceptance targets of the scale-out issue", ""] + targets(results) + ["", static]
    return "\n".join(lines) + "\n"


def _imports_floor(results: list[tuple[Case, dict]]) -> str:
    """The RSS after the imports of the largest end-to-end case of each configuration, as a sentence."""
    floors = []
    for config in CONFIGS:
        e2e = [(c, r) for c, r in results if c.kind == "e2e" and c.config == config]
        if e2e:
            case, r = max(e2e, key=lambda cr: (cr[0].total, cr[0].demos))
            floors.append(f"{r['rss_imports_mb']:,.0f} MB (`{config}`, {case.total:,} frames)")
    if not floors:
        return ""
    return " In this run the floor, Python included, is " + " and ".join(floors) + "."


def memory_table(results: list[tuple[Case, dict]], config: str = "paper") -> list[str]:
    """RSS by stage of the largest end-to-end case of ``config`` (the stage functions' RSS before, after,
    and the process's peak so far)."""
    e2e = [(c, r) for c, r in results if c.kind == "e2e" and c.config == config and r.get("memory")]
    if not e2e:
        return []
    case, r = max(e2e, key=lambda cr: (cr[0].total, cr[0].demos))
    lines = [
        "",
        f"RSS by stage, end to end at {case.total:,} frames ({case.demos} x {case.frames}, {case.dims}-D, "
        f"`{config}`), MB (after the imports: {r['rss_imports_mb']:,.0f}); the peak is the process's "
        "high-water mark at the end of the stage; a row per call, in the order the calls end (the calls "
        "inside `curate_consensus` come before it):",
        "",
        *_header("stage", "RSS before", "RSS after", "peak so far"),
    ]
    for row in r["memory"]:
        before, after, peak = (f"{row[k]:,.0f}" for k in ("before", "after", "peak"))
        lines.append(f"| `{row['stage']}` | {before} | {after} | {peak} |")
    return lines


def images_table(results: list[tuple[Case, dict]]) -> list[str]:
    """A dataset with an image column, curated with the column streamed and read at once."""
    rows = [(c, r) for c, r in results if c.kind == "images"]
    if not rows:
        return []
    lines = ["", "## Image columns", ""]
    lines += [
        "LeRobot stores an `image` feature as encoded frames inside the data files. `pacer-curate` does not "
        "read such columns with the others (`dataset_io.STREAMED_DTYPES`): the curation holds the columns "
        "it reads, and the writer copies the images from IN one data file at a time "
        "(`tests/io/test_streamed_columns.py` checks that OUT is the same bytes either way); a v2.1 "
        "input's too, since 2026-12-22 (its episode files are read one at a time; not timed here). The case "
        "below (`benchmarks.scale`, kind `images`) has random image bytes (`image kB` per frame) in data "
        f"files of about {IMAGE_FILE_MB} MB; `read at once` is the same run with the column read with the "
        "rest, as before. `total` is the `curate_dataset` call.",
        "",
        *_header("config", "frames", "demos x frames", "dims", "image kB", "IN data (MB)", "columns",
                 "total (s)", "peak RSS (MB)", text=1),
    ]  # fmt: skip
    for case, r in rows:
        for how, run in (("image column streamed", r), ("read at once", r["read_at_once"])):
            cells = [
                case.image_kb,
                f"{r['in_data_mb']:,.0f}",
                how,
                _fmt_s(run["total"]),
                f"{run['rss_mb']:,.0f}",
            ]
            lines.append(_size(case, run) + "".join(f"| {c} " for c in cells) + "|")
    return lines


def _find(results: list[tuple[Case, dict]], kind: str, demos: int, frames: int, dims: int, config: str):
    for case, r in results:
        if case.jobs is None and (case.kind, case.demos, case.frames, case.dims, case.config) == (
            kind,
            demos,
            frames,
            dims,
            config,
        ):
            return r
    return None


def _startup_result(results: list[tuple[Case, dict]]) -> dict:
    return next((r for c, r in results if c.kind == "startup"), {})


def _startup(results: list[tuple[Case, dict]]) -> dict:
    return _startup_result(results).get("startup", {})


def startup_table(results: list[tuple[Case, dict]]) -> list[str]:
    """Seconds a fresh process takes: ``--help``, and a whole curation of a small dataset, without and with
    a bytecode cache."""
    r = _startup_result(results)
    measured = r.get("startup")
    if not measured:
        return []
    data = r.get("dataset")
    dataset = ""
    if data:
        total = data["demos"] * data["frames"]
        dataset = (
            f" The curations read a LeRobot v3.0 dataset of {total:,} frames ({data['demos']} demos x "
            f"{data['frames']} frames, {data['dims']}-D, `make_arrays` + `write_dataset`, as the end-to-end "
            "cases) and write OUT anew: the imports, the read, the curation (with `--jobs` at its default, "
            "every usable core) and the write, as a user's `pacer-curate IN OUT` run pays them."
        )
    lines = ["", "## Start-up", ""]
    lines += [
        f"`benchmarks.scale.run_startup`: the wall time of a fresh process (best of {r.get('best_of', 3)}), "
        "with every module compiled from source (an empty `PYTHONPYCACHEPREFIX` and "
        "`PYTHONDONTWRITEBYTECODE=1`, as this environment runs) and with a warm bytecode cache (what an "
        f"installed package usually has).{dataset}",
        "",
        *_header("command", "no bytecode cache (s)", "bytecode cache (s)"),
    ]
    for name, t in measured.items():
        lines.append(f"| {name} | {t['uncached']:.2f} | {t['cached']:.2f} |")
    return lines


def targets(results: list[tuple[Case, dict]]) -> list[str]:
    out = []
    startup = _startup(results)
    help_time = startup.get("`pacer-curate --help`")
    if help_time:
        worst = max(help_time.values())
        out.append(
            f"- `pacer-curate --help` under 1 s: **{'met' if worst < 1 else 'not met'}** "
            f"({help_time['uncached']:.2f} s without a bytecode cache, {help_time['cached']:.2f} s with one)."
        )
    r = _find(results, "arrays", 1000, 100, 14, "paper")
    if r and r.get("naive"):
        fast = _stage(r["timings"], "ribbon", "trust", "repair")
        slow = _stage(r["naive"]["timings"], "ribbon", "trust", "repair")
        same = r["naive"]["weights_identical"]
        met = slow / fast >= 20 and same
        out.append(
            f"- ribbon+trust+repair >= 20x faster than the naive per-demo reference at 100k frames from 1000 "
            f"demos, identical weights (`paper`): **{'met' if met else 'not met'}** ({slow / fast:.0f}x, "
            f"{fast:.2f} s vs {slow:.1f} s, weights {'identical' if same else 'DIFFERENT'})."
        )
    for config in CONFIGS:
        for demos, frames, limit in [(1000, 1000, 60), (5000, 200, 60)]:
            r = _find(results, "e2e", demos, frames, 14, config)
            if r:
                met = r["total"] < limit
                fresh = r["total"] + r.get("imports", 0.0)
                out.append(
                    f"- {demos * frames:,} frames ({demos} demos x {frames} frames, 14-D, `{config}`) end to "
                    f"end under {limit} s: **{'met' if met else 'not met'}** for the `curate_dataset` call "
                    f"({r['total']:.1f} s); a fresh process adds its one-off imports "
                    f"({r.get('imports', 0.0):.1f} s, measured in the case's process): {fresh:.1f} s in all "
                    f"(limit {limit} s)."
                )
        out += _small_target(results, config, limit=4.0)
        big = [r for c, r in results if c.total >= 1_000_000 and c.kind == "e2e" and c.config == config]
        if big:
            worst = max(r["rss_mb"] for r in big)
            met = worst <= 1536
            out.append(
                f"- peak RSS at 1M frames <= 1.5 GB (end to end, imports included, `{config}`): "
                f"**{'met' if met else 'not met'}** (worst {worst:,.0f} MB; see 'Where the memory goes')."
            )
    return out or ["- (no acceptance case in this run)"]


def _small_target(results: list[tuple[Case, dict]], config: str, limit: float) -> list[str]:
    """The 36k-frame target, judged on the wall time of a fresh ``pacer-curate IN OUT`` process (the
    start-up table, with a bytecode cache); the ``curate_dataset`` call of the e2e case only as context."""
    demos, frames, dims = STARTUP_DATA
    what = f"{demos * frames:,} frames ({demos} demos x {frames} frames, {dims}-D, `{config}`) end to end"
    r = _find(results, "e2e", demos, frames, dims, config)
    call = f"; the `curate_dataset` call alone: {r['total']:.1f} s" if r else ""
    t = _startup(results).get(_curation_name(config))
    if t:
        met = t["cached"] < limit
        return [
            f"- {what} under {limit:g} s, a fresh process: **{'met' if met else 'not met'}** "
            f"({t['cached']:.1f} s with a bytecode cache, {t['uncached']:.1f} s without one, for "
            f"{_curation_command(config)}{call})."
        ]
    if r:
        return [
            f"- {what} under {limit:g} s, a fresh process: **not measured** (judged on a fresh "
            f"{_curation_command(config)} process in the start-up table, which this run did not time{call})."
        ]
    return []


STATIC = """## How the exact leave-one-out kernel scales

`pacer_curate.trust` computes the statistics of Sec. 3.4 exactly (the same floats as masking each demo
out and sorting the rest; `tests/engine/test_trust_kernel.py` checks this bit for bit against a per-demo
loop, and the golden hashes of `tests/engine/test_golden_outputs.py` are unchanged) without a copy of the
bin per demo:

* the LOO median of every demo comes from one sort per coordinate and bin: the k-th smallest value not
  owned by demo i sits at sorted position k + #{t : p_t - t <= k}, where p_t are the positions of the demo's
  own values (one `searchsorted`), so the anchors cost O(n_b d log n_b) per bin instead of
  O(D_b n_b d log n_b);
* the median and MAD of the other demos' residuals r_ju^(-i) = ||a_ju - alpha^(-i)|| are order statistics
  of D_b x n_b numbers per bin, but all of them are within delta_i = ||alpha^(-i) - p|| of rho_j =
  ||a_j - p|| for one reference point p of the bin (triangle inequality). Frames whose bound lies wholly
  below or above the selection window are only counted; the exact residual (with `np.linalg.norm`'s own
  arithmetic, so the selected values are the same floats) is formed only inside the window (the 'exact
  residuals formed' column above; `test_large_bins_match_and_touch_few_frames_exactly` bounds it), and
  never as a demos x frames x dims array.

## Where the time goes, and more than one core

* **The learned phase** (`phase.ranking_scores`) trains g_psi, a float32 MLP in numpy (`phase.Scorer`:
  two hidden layers of 64 with SiLU, the forward and backward passes written out; `phase.Adam`, the update
  of `torch.optim.Adam`), on one BLAS thread (`threadpoolctl`: a network this small only loses to BLAS
  threads), on 4096 frames per step (2 x `pairs_per_step`), then scores every frame in blocks of
  `phase.SCORE_ROWS`. Each pass goes by fixed blocks of `phase.SCORER_BLOCK_ROWS` (1024) rows that two
  threads share (`phase.SCORER_THREADS`, at most `--jobs`; numpy's kernels release the GIL): ~1.4x per
  step, and the blocks, so the floats, do not depend on the thread count (the sums over rows stay whole
  products; on this machine the scores are also bit-identical to one pass over the whole batch, and the
  golden hashes did not change). The passes reuse their (rows, hidden) buffers from
  step to step: fresh 1 MB arrays at every step cost more than the arithmetic (the allocator hands them
  back to the system and page-faults them in again). `tests/engine/test_phase_methods.py` checks the
  gradients against torch's autograd and the Adam step against `torch.optim.Adam` to float32 rounding
  (torch only in the tests). Both configurations run all 400 steps: `--phase-early-stop 0.002` (a prefix
  of the fixed-step run) stops after ~50 steps on the 36k set but gave a less monotone phase and weaker
  detection on the Franka recipe's demos (docs/phase.md, recipes/franka_wipe/notes.md), so it stays an
  option.
* **The aligned consensus** (`default`'s trust stage) is most of the default's time at 1M frames: per phase
  bin, a distance product between the bin's frames and the candidate frames of at most 33 demos, then a
  projection on each matched demo's polyline and two coordinate-wise medians. The bins are independent,
  so `consensus.aligned_statistics` splits them (balanced by queries x candidates) among `--jobs`
  processes (default: every usable core), forked so they read the inputs without a copy and write their
  rows into shared memory, one BLAS thread each; the floats do not depend on the split
  (`tests/engine/test_consensus.py` compares 1, 2, 3 and all cores). Threads did not help here: numpy's
  kernels on these cache-sized blocks hold the GIL long enough that two threads ran no faster than one.
  The `default, --jobs 1` row of the arrays table is the same case in one process. `--engine ray` keeps it
  in the driver (`jobs=1`): forking a Ray driver is not safe.
* **Noise and machines.** Times on this VM vary by up to about 20% between runs of the same code (the
  first touch of fresh memory is slow here, and the CPU share varies), and more between the VM's CPUs:
  on the Intel Xeon (AVX-512) of 2026-12-16 every target above was met (the 36k-frame fresh process in
  3.1-5.5 s, the 1M-frame default in 40.6 s); on the AMD EPYC (AVX2) of 2026-12-17 the same code and
  cases ran 1.5-2.4x slower, the 36k-frame targets were missed (6.5-11.6 s against 4 s; the learned
  phase is most of it: 3.9 of 4.5 s when that curation was profiled in one process) and the 1M-frame
  default came within 4-5 s of its 60 s limit. On 2026-12-22 (an AMD EPYC with AVX-512, the same code)
  the VM's speed changed within one run by more than that: the start-up case alone
  (`--case startup:0:0:0`, 01:46 UTC, after an idle spell) gave the default's 36k-frame fresh process in
  4.29 s without a bytecode cache and 2.66 s with one (the paper preset 3.77 / 2.06 s, `--help` 0.34 /
  0.08 s); the full grid started 15 min later ran its `paper` cases at 0.5-1.3x this page's times, then
  its `default` cases at 1.0-1.8x them (1.6-1.8x at 1M frames, end to end 91-94 s), and its own start-up
  case gave 14.13 / 8.09 s. The scorer of the learned phase alone (36k frames, one thread) took 1.3 s
  at 01:46 and 2.1-4.4 s after the grid, idle cores or not, with no CPU steal counted. That run's page
  was not kept (it measured the hour more than the code; its raw results are described here only).
  Compare rows only within one page.

## Where the memory goes

One float64 (N, d) array is 112 MB at 1M frames x 14-D. Reading the RSS-by-stage tables above:

* **imports** (before any data): a curation process imports neither torch, LeRobot nor datasets any more
  (the learned phase is numpy; `dataset_io` writes LeRobot's files with hand-written copies of its
  functions, each pinned to LeRobot's bytes and floats by a test), nor scikit-learn's metrics. What
  remains: numpy, pyarrow, pandas (pyarrow's array conversions import it), scipy.ndimage (the
  consensus's running medians of more than `consensus._RANK_FILTER_ELEMENTS` values, `default` only:
  smaller ones partition each window in numpy, which beats the import) and,
  in a `pacer-curate` process, typer and rich for the command line (not in the cases' floor: they call
  `curate_dataset`).@IMPORTS_FLOOR@
* **allocator** (not applied; `benchmarks.scale.run_e2e` on the 5000 x 200 `paper` case in one process
  with the setting made first, when a curation still imported torch): a fixed glibc `M_MMAP_THRESHOLD` of
  1 MB returns freed arrays to the system and lowered the peak, but costs a page fault per large
  allocation and made the run markedly slower; `pyarrow.jemalloc_set_decay_ms(0)` lowered the peak less.
* **reading** (`dataset_io.read_dataset`, then `curation.curate_dataset`): the arrow table (float32 state
  and action) plus float64 copies of state and action from `SourceDataset.vector` and the NaN checks. The
  parquet files are decoded with Arrow's system allocator, whose free pages are handed back after the read
  (`dataset_io._system_pool`): with Arrow's default (mimalloc) the freed decode buffers of a large read
  stayed resident. State and action are converted to float64 once (`SourceDataset.vector` caches a
  read-only array for validation and curation). Columns of `image` features are not read at all
  (`dataset_io.STREAMED_DTYPES`; see "Image columns" above).
* **phase** (`phase.estimate_phase_report`): the learned phase scores the frames in blocks of
  `phase.SCORE_ROWS` (8192 rows; one batch of all frames would hold (N, 64) float32 activations per
  layer); `phase_quality.state_geometry` holds a standardised copy of the state, its
  prefix sums until the demo ends are read off, and the distances to each demo's start in blocks of
  demos (`phase_quality.GEOMETRY_ELEMENTS`).
* **the group stage of `pacer_curate.pipeline`**: one task in frame order is curated on views of the
  caller's arrays (no per-group copies), the action is used as is without `residual='pace'`, and the
  repair (`pipeline._repair`, `repair.pseudo_labels`, `repair.choose_tangent`) runs in blocks of
  `repair.BLOCK_ELEMENTS` (1M values) with in-place arithmetic: the per-frame ribbon direction and the
  anchor fallback are gathered per block, so the repair adds the (N, d) target and a few 8 MB blocks (the
  same floats as one vectorised pass). `ema_smooth` smooths the target in place.
* **trust, `paper`** (`pacer_curate.trust`): the (N, d) anchor of `LooStats` plus O(n_b d) per bin and
  the candidate pairs, chunked at `_CHUNK_ELEMENTS` (4M elements, 32 MB) per block; no demos x frames x
  dims array, no per-demo copy of a bin.
* **trust, `default`** (`pacer_curate.consensus`): the phase-bin LOO statistics of the actions are
  computed only if the consensus reads them (`pipeline._LazyStats`; `align='nearest'` forms its own
  anchors), and the aligned statistics go in chunks of at most 4M (query, candidate) pairs; the
  consensus holds a handful of (N, d) arrays (its anchors, the state and action deviations, the
  differences the gain G is fitted on, the residual vectors) while it fits G and pools the evidence.
  With `--jobs` > 1 the aligned anchors live in shared anonymous memory that the forked workers fill;
  a worker's own allocations are its chunk buffers and the polyline blocks of its bins (its `ru_maxrss`
  in the tables also counts the parent's pages it reads, which are shared, not copied).
* **writing** (`dataset_io.write_curated`): the arrow columns of the new features (float32) and
  per-episode stats from blocks of equal-length episodes (`_STATS_BLOCK`, 4M comparisons, instead of
  LeRobot's 5000-bin histogram per dimension and episode: the same floats, checked in
  `tests/engine/test_performance.py`); data files are written on up to 4 threads, byte-identical to
  sequential writes. Streamed (image) columns are read back from IN one episode (one parquet row group)
  at a time as each episode's row group is written (`write_table_one_row_group_per_episode(complete=)`),
  so the images never sit in memory together: what must meet in one place for the exact medians is the
  numeric state and action (float64, 8 bytes x d per frame), not the camera data. Reading a v2.1 input
  still reads every column (its files are converted to the v3.0 layout, sized by their bytes).

## Beyond one machine: Ray

`pacer_curate.ray_engine.curate_ray(state, action, episode_index, config, *, group=None, frame_index=None,
progress=False, address=None, blocks=None)` takes the arguments and gives the result of
`pacer_curate.pipeline.curate` (plus `address` and `blocks`). Install the extra:
`pip install 'pacer-curate[ray]'`.

How the work divides:

* tasks (groups) are independent, and within a task the phase bins are independent for the leave-one-out
  statistics, but a bin's values must meet in one place for exact medians: the unit of work is a block of
  whole (task, bin) cells. Bins are cut into blocks of about equal frame counts (`BLOCKS_PER_CPU` = 4 per
  cluster CPU), each block runs `pacer_curate.trust.loo_statistics` in one Ray task, and the results are
  scattered back by frame (`ray_loo_statistics`);
* the phase is fitted on the driver, per task, on all of the task's states with the local seed, so the
  phases (and bins) are the same numbers as locally; the ribbon (per-bin medians) and the repair (a
  per-frame map) are linear in the frames and run on the driver in the local engine's own code;
* hence the same floats as the local engine (`tests/engine/test_ray_engine.py` compares 200-demo datasets
  on a 2-CPU in-process cluster).

On a real cluster (Ray >= 2.50; the nodes need pacer-curate installed, e.g. through a runtime env):

```bash
ray job submit --address http://HEAD:8265 \\
    --runtime-env-json '{"pip": ["pacer-curate[ray]"]}' \\
    -- python -m pacer_curate.ray_engine \\
       s3://bucket/lerobot/my_dataset s3://bucket/lerobot/my_dataset_pacer --address auto
```

`python -m pacer_curate.ray_engine IN OUT` reads IN from a local folder or any pyarrow filesystem URI
(`s3://`, `gs://`, `hdfs://`, `abfs://`; credentials as pyarrow resolves them, e.g. the usual AWS
environment variables): it is staged to local disk with `pyarrow.fs.copy_files`, curated with the LOO
statistics on the cluster, written locally and uploaded to OUT. In Python:

```python
from pacer_curate.ray_engine import curate_ray, curate_dataset_ray
result = curate_ray(state, action, episode_index, config, group=task, frame_index=frame, address="auto")
record = curate_dataset_ray("s3://bucket/in", "s3://bucket/out", config, address="auto")
```

What does not scale out yet: the arrays pass through the driver (one machine must hold N x d float64), and
the learned phase trains on the driver (a sample of pairs; it is a small MLP). For data beyond one
machine's memory, the next step is to read the parquet with `ray.data.read_parquet`, group by (task, bin)
with `groupby(...).map_groups(...)` for the LOO statistics and run the repair as `map_batches` by episode.
"""


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.scale", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny cases, a smoke test in seconds")
    parser.add_argument("--no-e2e", action="store_true", help="skip the dataset read+write cases")
    parser.add_argument(
        "--case", action="append", default=[], help="kind:demos:frames:dims[:paper|default][:naive][:jobsN]"
    )
    parser.add_argument("--config", choices=sorted(CONFIGS), default=None, help="only this configuration")
    parser.add_argument("--out", type=Path, default=None, help=f"markdown to write (default {DOC})")
    parser.add_argument("--timeout", type=float, default=1800.0, help="seconds per case")
    parser.add_argument(
        "--raw", type=Path, default=None, help=f"measurements as JSON (default with the doc: {RAW})"
    )
    parser.add_argument("--render-only", type=Path, default=None, help="render the doc from a --raw JSON")
    parser.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--data", type=Path, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        worker(Case(**json.loads(args.worker)), args.quick, args.data)
        return

    if args.render_only:
        raw = json.loads(args.render_only.read_text())
        results = [(Case(**c), r) for c, r in raw["results"]]
        text = render(results, raw["command"], raw["machine"], raw["quick"], raw["load"], raw.get("when"))
        _write(text, args.out or DOC)
        return
    cases = QUICK if args.quick else FULL
    if args.case:
        cases = []
        for spec in args.case:
            kind, demos, frames, dims, *flags = spec.split(":")
            config = next((f for f in flags if f in CONFIGS), "paper")
            jobs = next((int(f[4:]) for f in flags if f.startswith("jobs")), None)
            image_kb = next(
                (int(f[6:-2]) for f in flags if f.startswith("images")), IMAGE_KB * (kind == "images")
            )
            cases.append(
                Case(kind, int(demos), int(frames), int(dims), "naive" in flags, config, jobs, image_kb)
            )
    if args.no_e2e:
        cases = [c for c in cases if c.kind != "e2e"]
    if args.config:  # the start-up case runs both presets
        cases = [c for c in cases if c.config == args.config or c.kind == "startup"]
    load_before = os.getloadavg()
    sys.path.insert(0, str(ROOT))
    from recipes.machine import describe_machine

    results = []
    for case in cases:
        t0 = time.perf_counter()
        try:
            result = run_case(case, args.quick, args.timeout)
        except RuntimeError as err:  # a shared checkout can be mid-edit for a moment: one retry
            print(f"{case.label}: {err}; retrying once in 30 s", flush=True)
            time.sleep(30)
            result = run_case(case, args.quick, args.timeout)
        results.append((case, result))
        if case.kind == "startup":
            runs = result["startup"].items()
            times = "; ".join(f"{k}: {v['uncached']:.2f} / {v['cached']:.2f} s" for k, v in runs)
            wall = time.perf_counter() - t0
            print(f"{case.label}: (no bytecode cache / cache) {times} ({wall:.0f} s wall)", flush=True)
            continue
        print(
            f"{case.label}{' +naive' if case.naive else ''}: {result['total']:.2f} s curate, "
            f"peak {result['rss_mb']:.0f} MB ({time.perf_counter() - t0:.0f} s wall)",
            flush=True,
        )
    command = "python -m benchmarks.scale" + (" " + " ".join(argv) if argv else "")
    if argv is None and len(sys.argv) > 1:
        command = "python -m benchmarks.scale " + " ".join(sys.argv[1:])
    load = (load_before, os.getloadavg())
    machine = describe_machine()
    when = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    text = render(results, command, machine, args.quick, load, when)
    out = args.out or (None if args.quick else DOC)
    raw_path = args.raw or (RAW if out == DOC else None)
    if raw_path:
        raw = dict(command=command, machine=machine, quick=args.quick, load=load, when=when)
        raw_path.parent.mkdir(parents=True, exist_ok=True)
        raw_path.write_text(json.dumps({**raw, "results": [(asdict(c), r) for c, r in results]}, indent=1))
    if out is None:
        print(text)
    else:
        _write(text, out)


def _write(text: str, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
