"""The scale benchmark runs, and the fast write path gives LeRobot's numbers and the same bytes."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _bench(tmp_path: Path, *args: str) -> str:
    out = tmp_path / "performance.md"
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks.scale", "--quick", "--out", str(out), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out.read_text()


def test_quick_benchmark_writes_the_doc(tmp_path):
    text = _bench(tmp_path, "--no-e2e")
    assert "`python -m benchmarks.scale --quick --out" in text and "cores" in text  # command and machine
    assert "Load average" in text  # how busy the box was
    row = next(line for line in text.splitlines() if line.startswith("| paper | 800 |"))
    assert row.rstrip().endswith("| yes |")  # the naive per-demo reference gave identical weights
    assert any(line.startswith("| default | 800 |") for line in text.splitlines())  # both configurations
    assert "`CurationConfig()`" in text and "`CurationConfig.from_preset('paper')`" in text


@pytest.mark.slow
def test_quick_benchmark_end_to_end(tmp_path):
    text = _bench(tmp_path)
    assert "## End to end" in text
    assert sum(line.startswith("| paper | 800 |") for line in text.splitlines()) == 2  # arrays and e2e


IMPORT_CHECK = """
import sys, tempfile
from pathlib import Path
import benchmarks.scale as s

s._imports(False, sys.argv[1])
assert not [m for m in s.NOT_IMPORTED if m in sys.modules], [m for m in s.NOT_IMPORTED if m in sys.modules]
assert all(m in sys.modules for m in s.CURATION_MODULES)
import pacer_curate
from pacer_curate.config import CurationConfig

with tempfile.TemporaryDirectory() as tmp:
    s.write_dataset(Path(tmp) / "in", s.make_arrays(40, 60, 4))
    before = set(sys.modules)
    cfg = CurationConfig.from_preset(sys.argv[1])
    pacer_curate.curate_dataset(Path(tmp) / "in", Path(tmp) / "out", cfg, jobs=1)
lazy = ("pacer_curate", "scipy", "tqdm", "threadpoolctl")
late = sorted(m for m in set(sys.modules) - before if m.startswith(lazy))
assert not late, late[:20]  # the curation imported nothing of these that _imports had not
assert not [m for m in s.NOT_IMPORTED if m in sys.modules]
print("OK")
"""


@pytest.mark.parametrize("config", ["default", "paper"])
def test_benchmark_imports_what_a_curation_imports_and_nothing_more(config):
    """The benchmark's import floor (``rss_imports_mb``) is a curation's: no torch, LeRobot, datasets or
    sklearn.metrics, and the curation then imports none of the engine's lazy modules inside a stage."""
    proc = subprocess.run(
        [sys.executable, "-c", IMPORT_CHECK, config],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "HF_HUB_OFFLINE": "1"},
    )
    assert proc.returncode == 0 and "OK" in proc.stdout, proc.stderr[-2000:]


def test_traced_stage_functions_exist():
    import importlib

    from benchmarks.scale import TRACED

    for module, names in TRACED.items():
        missing = [n for n in names if not hasattr(importlib.import_module(module), n)]
        assert not missing, (module, missing)


def test_startup_table_and_the_small_target_are_judged_on_a_fresh_process():
    from benchmarks.scale import Case, _curation_name, render

    startup = {
        "`pacer-curate --help`": {"uncached": 0.5, "cached": 0.2},
        _curation_name("default"): {"uncached": 5.5, "cached": 3.5},
        _curation_name("paper"): {"uncached": 6.0, "cached": 4.5},
    }
    e2e = dict(timings={}, total=1.0, rss_mb=300.0, rss_imports_mb=120.0, imports=2.0, memory=[])
    dataset = dict(demos=200, frames=180, dims=14)
    results = [
        (Case("startup", 0, 0, 0), dict(startup=startup, best_of=3, dataset=dataset, total=0.0, timings={})),
        (Case("e2e", 200, 180, 14, config="default"), e2e),
        (Case("e2e", 1000, 1000, 14, config="default"), {**e2e, "total": 30.0}),
    ]
    lines = render(results, "python -m benchmarks.scale", "a box", quick=False).splitlines()
    assert "| `pacer-curate IN OUT --overwrite --quiet` (36,000 frames, 14-D) | 5.50 | 3.50 |" in lines
    assert (
        "| `pacer-curate IN OUT --overwrite --quiet --preset paper` (36,000 frames, 14-D) | 6.00 | 4.50 |"
        in lines
    )
    small = {line.split("`")[1]: line for line in lines if line.startswith("- 36,000 frames")}
    assert sorted(small) == ["default", "paper"]
    assert "**met** (3.5 s with a bytecode cache, 5.5 s without one" in small["default"]
    assert "the `curate_dataset` call alone: 1.0 s" in small["default"]  # context, not the judged time
    assert "**not met** (4.5 s with a bytecode cache" in small["paper"]
    big = next(line for line in lines if line.startswith("- 1,000,000 frames (1000 demos"))
    assert "**met** for the `curate_dataset` call (30.0 s)" in big and "32.0 s in all" in big
    assert "In this run the floor, Python included, is 120 MB (`default`, 1,000,000 frames)." in "\n".join(
        lines
    )


def test_naive_reference_is_the_per_demo_loop():
    from benchmarks.scale import make_arrays, naive_loo_statistics
    from pacer_curate.trust import loo_statistics

    data = make_arrays(30, 20, 4)
    bin_index = np.tile(np.repeat(np.arange(5), 4), 30)
    fast = loo_statistics(data["action"], bin_index, data["episode"], 5)
    slow = naive_loo_statistics(data["action"], bin_index, data["episode"], 5)
    for field in ("anchor", "median_residual", "mad", "support"):
        assert np.array_equal(getattr(fast, field), getattr(slow, field), equal_nan=True), field


def lerobot_episode_stats(values, feature, bounds):
    from lerobot.datasets.compute_stats import compute_episode_stats

    values = np.asarray(values, dtype=np.float64).reshape(len(values), -1)
    return [
        compute_episode_stats({"x": values[a:b]}, {"x": feature})["x"] if b > a else {} for a, b in bounds
    ]


@pytest.mark.parametrize("kind", ["normal", "ties", "constant", "float32", "tiny", "huge"])
@pytest.mark.parametrize("dims", [1, 14])
def test_episode_stats_are_lerobots_floats(monkeypatch, rng, kind, dims):
    import pacer_curate.dataset_io as io

    lengths = np.r_[rng.choice([0, 1, 2, 3, 17, 120], size=30), np.full(20, 50)]
    n = int(lengths.sum())
    x = {
        "normal": lambda: rng.normal(size=(n, dims)),
        "ties": lambda: rng.integers(-2, 3, size=(n, dims)).astype(np.float64),
        "constant": lambda: np.repeat(rng.normal(size=(lengths.size, dims)), lengths, axis=0),
        "float32": lambda: rng.uniform(0.02, 1, size=(n, dims)).astype(np.float32).astype(np.float64),
        "tiny": lambda: rng.normal(size=(n, dims)) * 1e-13,
        "huge": lambda: rng.normal(size=(n, dims)) * 1e9,
    }[kind]()
    ends = np.cumsum(lengths)
    bounds = list(zip((ends - lengths).tolist(), ends.tolist(), strict=True))
    feature = {"dtype": "float32", "shape": [dims], "names": None}
    monkeypatch.setattr(io, "_STATS_BLOCK", 5000)  # several blocks per length
    fast, ref = io.episode_stats(x, feature, bounds), lerobot_episode_stats(x, feature, bounds)
    for f, r in zip(fast, ref, strict=True):
        assert list(f) == list(r)
        for key in r:
            assert np.asarray(f[key]).dtype == r[key].dtype and np.shape(f[key]) == r[key].shape, key
            np.testing.assert_array_equal(f[key], r[key], err_msg=key)


def _tree(root: Path) -> dict[str, str]:
    skip = ("meta/pacer/curation.json", "README.md")  # carry timings and dates
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.relative_to(root).as_posix() not in skip
    }


def test_written_dataset_has_the_reference_writers_bytes(tmp_path, monkeypatch):
    """Threaded data files and the fast stats write what sequential writes and LeRobot's stats write."""
    import pacer_curate
    import pacer_curate.dataset_io as io
    from benchmarks.scale import make_arrays, write_dataset
    from pacer_curate.config import CurationConfig, PhaseConfig

    data = make_arrays(12, 30, 3)
    keep = ~((data["episode"] == 4) & (data["frame"] > 0))  # one one-frame episode
    data = {k: v[keep] for k, v in data.items()}
    write_dataset(tmp_path / "in", data, frames_per_file=100)  # several data files
    cfg = CurationConfig(bins=8, phase=PhaseConfig(method="time"))
    pacer_curate.curate_dataset(tmp_path / "in", tmp_path / "fast", cfg)

    class Serial:
        def __init__(self, max_workers):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def map(self, fn, items):
            return map(fn, items)

    import concurrent.futures

    monkeypatch.setattr(concurrent.futures, "ThreadPoolExecutor", Serial)
    monkeypatch.setattr(io, "episode_stats", lerobot_episode_stats)
    pacer_curate.curate_dataset(tmp_path / "in", tmp_path / "reference", cfg)
    fast, reference = _tree(tmp_path / "fast"), _tree(tmp_path / "reference")
    assert len([p for p in fast if p.startswith("data/")]) >= 3
    assert fast == reference


def test_phase_scores_frames_in_blocks_as_one_batch_does_to_float32_rounding(monkeypatch, rng):
    from pacer_curate import phase
    from pacer_curate.config import PhaseConfig

    state = rng.normal(size=(3000, 5)).cumsum(axis=0)
    episode = np.repeat(np.arange(10), 300)
    config = PhaseConfig(steps=5, pairs_per_step=64)
    monkeypatch.setattr(phase, "SCORE_ROWS", 10**9)
    one_batch = phase.ranking_scores(state, episode, config, seed=3)
    for rows in (256, 1024):  # not divisors of 3000: a short last block, as at any N
        monkeypatch.setattr(phase, "SCORE_ROWS", rows)
        blocked = phase.ranking_scores(state, episode, config, seed=3)
        # the same function to float32 rounding: how a GEMM splits its rows into kernel tiles (and among
        # OpenBLAS's threads) depends on its row count and the CPU; on an AVX2 machine (OpenBLAS's Haswell
        # kernels) rows of a remainder tile differ from a full tile's in the last bit (<= 2 ulp measured)
        np.testing.assert_allclose(
            blocked, one_batch, rtol=0, atol=4 * np.spacing(np.float32(np.abs(one_batch).max()))
        )
        # and a given block size always gives the same bytes
        assert np.array_equal(phase.ranking_scores(state, episode, config, seed=3), blocked)
