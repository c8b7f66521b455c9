"""The Ray engine gives the local engine's numbers: LOO statistics in Ray tasks, same weights and targets.

Starts a 2-CPU Ray cluster in this process; skipped (with the reason) when Ray is not installed
(``pip install 'pacer-curate[ray]'``).
"""

from __future__ import annotations

import numpy as np
import pytest

from pacer_curate import CurationConfig, PhaseConfig, ray_engine  # ray_engine imports Ray lazily
from pacer_curate.pipeline import curate
from pacer_curate.synthetic import make_demos
from pacer_curate.trust import loo_statistics

ray = pytest.importorskip("ray", reason="the Ray engine needs the extra: pip install 'pacer-curate[ray]'")


@pytest.fixture(scope="module")
def cluster():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def demos():
    return make_demos(n_demos=200, dim=3, frames=(8, 14), seed=5)


CONFIGS = {
    "paper_learned_phase": CurationConfig(bins=12, phase=PhaseConfig(steps=30, pairs_per_step=256)),
    "centred_pace_widen_kappa": CurationConfig(
        bins=40, z_score="centred", residual="pace", no_support="widen", kappa=0.5, phase=PhaseConfig("time")
    ),
    "without_loo": CurationConfig(bins=12, leave_one_out=False, phase=PhaseConfig("time")),
}


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_ray_engine_equals_the_local_engine(cluster, demos, name):
    cfg = CONFIGS[name]
    local = curate(demos.state, demos.action, demos.episode_index, cfg, frame_index=demos.frame_index)
    on_ray = ray_engine.curate_ray(
        demos.state, demos.action, demos.episode_index, cfg, frame_index=demos.frame_index, blocks=5
    )
    np.testing.assert_allclose(on_ray.weight, local.weight, rtol=0, atol=1e-6)
    np.testing.assert_allclose(on_ray.target, local.target, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(on_ray.bin, local.bin)
    np.testing.assert_array_equal(on_ray.support, local.support)
    assert on_ray.tangent == local.tangent and on_ray.warnings == local.warnings


def test_tasks_and_shuffled_frames(cluster, demos, rng):
    perm = rng.permutation(len(demos.episode_index))
    task = (demos.episode_index % 2)[perm]  # two tasks, 100 demos each
    cfg = CurationConfig(bins=16, phase=PhaseConfig("time"))
    args = (demos.state[perm], demos.action[perm], demos.episode_index[perm], cfg)
    local = curate(*args, group=task, frame_index=demos.frame_index[perm])
    on_ray = ray_engine.curate_ray(*args, group=task, frame_index=demos.frame_index[perm])
    np.testing.assert_allclose(on_ray.weight, local.weight, rtol=0, atol=1e-6)
    np.testing.assert_allclose(on_ray.target, local.target, rtol=0, atol=1e-6)
    assert sorted(on_ray.ribbons) == [0, 1]


def test_distributed_statistics_are_the_same_floats(cluster, demos):
    from pacer_curate.phase import time_phase
    from pacer_curate.ribbon import assign_bins

    bin_index = assign_bins(time_phase(demos.episode_index), 24)
    local = loo_statistics(demos.action, bin_index, demos.episode_index, 24)
    remote = ray_engine.ray_loo_statistics(demos.action, bin_index, demos.episode_index, 24, blocks=7)
    for field in ("anchor", "median_residual", "mad", "support"):
        assert np.array_equal(getattr(remote, field), getattr(local, field), equal_nan=True), field


@pytest.mark.parametrize("n_blocks", [1, 3, 50])
def test_blocks_hold_whole_bins_and_every_frame_once(rng, n_blocks):
    bin_index = rng.integers(0, 20, 500)
    bin_index[bin_index == 7] = 8  # an empty bin
    blocks = ray_engine.bin_blocks(bin_index, 20, n_blocks)
    assert 1 <= len(blocks) <= min(n_blocks, 19)
    np.testing.assert_array_equal(np.sort(np.concatenate(blocks)), np.arange(500))
    owners = [set(bin_index[b].tolist()) for b in blocks]
    assert all(a.isdisjoint(b) for i, a in enumerate(owners) for b in owners[i + 1 :])


def test_dataset_entry_point_stages_and_matches_the_local_curation(cluster, tmp_path, monkeypatch):
    """``python -m pacer_curate.ray_engine``'s path: stage IN through a pyarrow filesystem URI, curate with
    the LOO statistics on Ray; the data files and stats are those of the local ``curate_dataset``."""
    import hashlib

    import pacer_curate
    from benchmarks.scale import make_arrays, write_dataset

    write_dataset(tmp_path / "src", make_arrays(10, 25, 3))
    staged = ray_engine.stage_in((tmp_path / "src").as_uri(), tmp_path / "staged")
    cfg = CurationConfig(bins=8, phase=PhaseConfig("time"))
    calls = []
    distributed = ray_engine.ray_loo_statistics
    monkeypatch.setattr(
        ray_engine, "ray_loo_statistics", lambda *a, **k: calls.append(1) or distributed(*a, **k)
    )
    record = ray_engine.curate_dataset_ray(str(staged), str(tmp_path / "ray_out"), cfg)
    assert calls  # the statistics did run on Ray
    pacer_curate.curate_dataset(tmp_path / "src", tmp_path / "local_out", cfg)
    assert record["summary"]["frames"] == 250

    def tree(root):
        return {
            p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*"))
            if p.is_file() and p.name not in ("curation.json", "README.md")
        }

    assert tree(tmp_path / "ray_out") == tree(tmp_path / "local_out")
    ray_engine.stage_out(tmp_path / "ray_out", (tmp_path / "uploaded").as_uri())
    assert tree(tmp_path / "uploaded") == tree(tmp_path / "ray_out")
