"""The scale benchmark runs, and the fast write path gives LeRobot's numbers and the same bytes."""

from __future__ import annotations

import hashlib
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


def test_phase_scores_frames_in_blocks_with_the_floats_of_one_batch(monkeypatch, rng):
    from pacer_curate import phase
    from pacer_curate.config import PhaseConfig

    state = rng.normal(size=(3000, 5)).cumsum(axis=0)
    episode = np.repeat(np.arange(10), 300)
    config = PhaseConfig(steps=5, pairs_per_step=64)
    monkeypatch.setattr(phase, "SCORE_ROWS", 10**9)
    one_batch = phase.ranking_scores(state, episode, config, seed=3)
    for rows in (256, 1024):  # not divisors of 3000: a short last block, as at any N
        monkeypatch.setattr(phase, "SCORE_ROWS", rows)
        assert np.array_equal(phase.ranking_scores(state, episode, config, seed=3), one_batch)


def _trained_scores(rng) -> tuple[np.ndarray, np.ndarray, object]:
    from pacer_curate.config import PhaseConfig

    state = rng.normal(size=(2000, 4)).cumsum(axis=0)  # a long drift: scores grow and saturate the loss
    episode = np.repeat(np.arange(8), 250)
    return state, episode, PhaseConfig(steps=150, pairs_per_step=256)


def test_phase_adam_gives_the_floats_of_torch_optim_adam(monkeypatch, rng):
    import torch

    from pacer_curate import phase

    state, episode, config = _trained_scores(rng)
    ours = phase.ranking_scores(state, episode, config, seed=1)

    class TorchAdam(torch.optim.Adam):
        def __init__(self, params, lr):
            super().__init__(params, lr=lr)

    monkeypatch.setattr(phase, "_Adam", TorchAdam)
    assert np.array_equal(phase.ranking_scores(state, episode, config, seed=1), ours)


def test_flushing_subnormals_changes_no_phase_score_and_is_undone(monkeypatch, rng):
    import torch

    from pacer_curate import phase

    state, episode, config = _trained_scores(rng)
    flushed = phase.ranking_scores(state, episode, config, seed=2)
    tiny = np.array([1e-310])
    assert (tiny * 0.5)[0] > 0.0  # subnormal arithmetic is back for numpy in this thread
    torch.set_flush_denormal(True)  # a caller that flushes keeps flushing
    try:
        phase.ranking_scores(state, episode, config, seed=2)
        assert (tiny * 0.5)[0] == 0.0
    finally:
        torch.set_flush_denormal(False)
    assert (tiny * 0.5)[0] > 0.0
    monkeypatch.setattr(torch, "set_flush_denormal", lambda on: True)
    assert np.array_equal(phase.ranking_scores(state, episode, config, seed=2), flushed)
