"""Phase methods for tasks that revisit states (aligned DTW, cyclic, auto) and the learned phase's options."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from benchmarks.phase_sets import circular_error
from pacer_curate.config import CurationConfig, PhaseConfig
from pacer_curate.phase import (
    _dtw_backtrack,
    aligned_phase,
    cyclic_phase,
    estimate_phase_report,
    normalise_scores,
    phase_rate,
)
from pacer_curate.phase_quality import kendall_tau
from pacer_curate.pipeline import curate
from pacer_curate.ribbon import assign_bins, unit_tangents
from pacer_curate.synthetic import make_demos
from pacer_curate.synthetic_tasks import (
    make_gait_demos,
    make_loop_demos,
    make_offset_demos,
    make_return_home_demos,
)

FAST = dict(steps=60, pairs_per_step=512)  # a short ranking loss: enough to see where it fails
BINS = 48


def _auto(demos, **phase):
    cfg = CurationConfig(bins=BINS, phase=PhaseConfig(**{**FAST, **phase}))
    return curate(demos.state, demos.action, demos.episode_index, cfg, frame_index=demos.frame_index)


def _median_tau(phase, demos) -> float:
    return float(np.nanmedian(kendall_tau(phase, demos.episode_index)))


@pytest.fixture(scope="module")
def home():
    demos = make_return_home_demos(n_demos=6, frames=(120, 180), seed=1)
    return demos, _auto(demos)


@pytest.fixture(scope="module")
def loop():
    demos = make_loop_demos(n_demos=6, frames=(120, 180), seed=1)
    return demos, _auto(demos)


@pytest.fixture(scope="module")
def gait():
    demos = make_gait_demos(n_demos=6, frames=(160, 240), seed=1)
    return demos, _auto(demos)


@pytest.mark.parametrize("name", ["home", "loop"])
def test_auto_gives_return_home_and_loop_demos_a_monotone_phase_that_matches_the_truth(name, request):
    demos, res = request.getfixturevalue(name)
    report = res.phase_quality[-1]
    assert report["method"] == "aligned" and report["requested"] == "auto" and report["verdict"] == "ok"
    assert "learned phase rejected" in report["reason"]
    assert _median_tau(res.phase, demos) >= 0.95  # measured 0.9996 (home) and 0.999 (loop)
    assert np.mean(np.abs(res.phase - demos.progress)) < 0.06  # the same stage in the same bin
    assert not any("phase:" in w for w in res.warnings)


def test_auto_gives_a_periodic_gait_the_cyclic_phase_within_a_tenth_of_a_cycle(gait):
    demos, res = gait
    report = res.phase_quality[-1]
    assert report["method"] == "cyclic" and report["cyclic"] and report["verdict"] == "ok"
    assert res.phase.min() >= 0.0 and res.phase.max() < 1.0
    assert circular_error(res.phase, demos.progress) <= 0.1  # measured 0.02
    assert report["kendall_tau_median"] >= 0.95  # of the unwrapped cycle count


def test_a_cyclic_phase_gives_the_ribbon_tangents_that_wrap_around_the_seam(gait):
    """The pipeline passes the phase's periodicity to the ribbon: its tangents are those of
    ``unit_tangents(..., cyclic=True)`` of its own medians, which differ at the seam's bins."""
    _, res = gait
    ribbon = res.ribbons[-1]
    np.testing.assert_array_equal(ribbon.t_s, unit_tangents(ribbon.alpha_s, cyclic=True))
    np.testing.assert_array_equal(ribbon.t_a, unit_tangents(ribbon.alpha_a, cyclic=True))
    assert not np.allclose(ribbon.t_s, unit_tangents(ribbon.alpha_s))


def test_auto_phase_spans_most_bins_of_every_demo_with_per_demo_offsets():
    demos = make_offset_demos(n_demos=8, dim=26, frames=(100, 150), seed=1)
    res = _auto(demos)
    bins = assign_bins(res.phase, BINS)
    for e in np.unique(demos.episode_index):
        b = bins[demos.episode_index == e]
        assert (b.max() - b.min() + 1) / BINS >= 0.8, e
    global_phase = _auto(demos, method="learned").phase  # the paper's global min-max squeezes them
    spans = [np.ptp(global_phase[demos.episode_index == e]) for e in np.unique(demos.episode_index)]
    assert min(spans) < 0.8


def test_auto_keeps_a_good_learned_phase_bit_for_bit():
    demos = make_demos(n_demos=6, dim=3, frames=(60, 90), seed=3)
    args = (demos.state, demos.action, demos.episode_index)
    auto = curate(*args, CurationConfig(bins=16, phase=PhaseConfig(**FAST)))
    learned = curate(*args, CurationConfig(bins=16, phase=PhaseConfig(method="learned", **FAST)))
    assert auto.phase_quality[-1]["method"] == "learned"
    assert auto.phase_quality[-1]["reason"].startswith("the learned phase is monotone")
    np.testing.assert_array_equal(auto.phase, learned.phase)
    np.testing.assert_array_equal(auto.target, learned.target)


def test_the_paper_preset_pins_the_paper_phase():
    phase = CurationConfig.from_preset("paper").phase
    assert (phase.method, phase.normalise, phase.early_stop) == ("learned", "global", 0.0)


def test_auto_is_deterministic_given_the_seed(home):
    demos, res = home
    again = _auto(demos)
    np.testing.assert_array_equal(res.phase, again.phase)
    assert res.phase_quality == again.phase_quality


def _naive_dtw(cost: np.ndarray) -> float:
    acc = np.full((cost.shape[0] + 1, cost.shape[1] + 1), np.inf)
    acc[0, 0] = 0.0
    for i, j in itertools.product(range(cost.shape[0]), range(cost.shape[1])):
        acc[i + 1, j + 1] = cost[i, j] + min(acc[i, j], acc[i, j + 1], acc[i + 1, j])
    return float(acc[-1, -1])


def test_vectorised_dtw_finds_an_optimal_path(rng):
    lengths = np.array([7, 12, 1, 9])
    cost = rng.uniform(0, 1, size=(4, 12, 10))
    b, i, j = _dtw_backtrack(cost, lengths)
    for demo, n in enumerate(lengths):
        mine = b == demo
        path = sorted(zip(i[mine], j[mine], strict=True))
        assert path[0] == (0, 0) and path[-1] == (n - 1, 9)
        steps = np.diff(np.array(path), axis=0)
        assert ((steps >= 0) & (steps <= 1)).all() and (steps.sum(axis=1) >= 1).all()  # monotone, connected
        total = sum(cost[demo, a, c] for a, c in path)
        assert total == pytest.approx(_naive_dtw(cost[demo, :n]))


def test_aligned_phase_rises_from_zero_to_one_in_every_demo():
    demos = make_return_home_demos(n_demos=5, frames=(40, 90), seed=4)
    phase = aligned_phase(demos.state, demos.episode_index)
    for e in np.unique(demos.episode_index):
        p = phase[demos.episode_index == e]
        assert (np.diff(p) >= -1e-12).all()
        assert p[0] < 0.05 and p[-1] > 0.95


def test_cyclic_phase_wraps_and_its_rate_does_not_step_back():
    demos = make_gait_demos(n_demos=4, frames=(150, 200), seed=2)
    phase, turns = cyclic_phase(demos.state, demos.episode_index)
    assert ((phase >= 0) & (phase < 1)).all()
    np.testing.assert_allclose(np.mod(turns, 1.0), phase, atol=1e-12)
    wraps = (np.diff(phase) < -0.5) & (np.diff(demos.episode_index) == 0)
    assert wraps.sum() >= 4 * 3  # at least three cycles per demo
    rate = phase_rate(phase, demos.episode_index, cyclic=True)
    plain = phase_rate(phase, demos.episode_index)
    assert rate.min() > 0.3 * np.median(rate)
    assert plain.min() < 0.11 * np.median(plain)  # without unwrapping each wrap is a step back, floored


def test_forced_methods_report_themselves():
    demos = make_loop_demos(n_demos=4, frames=(60, 80), seed=0)
    for method in ("time", "aligned", "cyclic"):
        _, report = estimate_phase_report(demos.state, demos.episode_index, PhaseConfig(method=method), 0, 16)
        assert report["method"] == report["requested"] == method
        assert len(report["candidates"]) == 1


def test_quantile_normalisation_is_not_stretched_by_outlying_frames():
    episode = np.repeat(np.arange(5), 100)
    score = np.tile(np.linspace(0, 1, 100), 5)
    score[[10, 250]] = [-30.0, 40.0]  # two glitches
    squeezed = normalise_scores(score, episode, "global")
    robust = normalise_scores(score, episode, "quantile", 0.01)
    assert np.ptp(squeezed[np.r_[100:200]]) < 0.05
    assert robust.min() == 0.0 and robust.max() == 1.0 and np.ptp(robust[100:200]) > 0.95


def test_early_stopping_runs_fewer_ranking_steps_and_keeps_a_monotone_phase():
    demos = make_demos(n_demos=5, dim=2, frames=(60, 80), segments_per_demo=(0, 0), seed=2)
    args = (demos.state, demos.episode_index)
    full, _ = estimate_phase_report(
        *args, PhaseConfig(method="learned", steps=200, pairs_per_step=256, early_stop=0.0), 0, 16
    )
    early_cfg = PhaseConfig(
        method="learned", steps=200, pairs_per_step=256, early_stop=1.0
    )  # stops at step 50
    early, report = estimate_phase_report(*args, early_cfg, 0, 16)
    assert not np.array_equal(full, early)
    assert report["kendall_tau_median"] >= 0.95
    with pytest.raises(ValueError, match="--phase-early-stop"):
        PhaseConfig(early_stop=-0.1)
    with pytest.raises(ValueError, match="--phase-method"):
        PhaseConfig(method="dtw")


# ------------------------------------------------------------------------------ the learned phase's MLP


def test_scorer_forward_and_gradients_are_torchs_autograd(rng):
    torch = pytest.importorskip("torch")
    from pacer_curate.phase import Scorer

    scorer = Scorer.init(5, 16, seed=3)
    x = rng.normal(size=(64, 5)).astype(np.float32)
    dg = rng.normal(size=64).astype(np.float32)
    g = scorer.forward(x)
    grads = scorer.backward(x, dg)
    net = torch.nn.Sequential(
        torch.nn.Linear(5, 16),
        torch.nn.SiLU(),
        torch.nn.Linear(16, 16),
        torch.nn.SiLU(),
        torch.nn.Linear(16, 1),
    )
    with torch.no_grad():
        for p, ours in zip(net.parameters(), scorer.params, strict=True):
            p.copy_(torch.from_numpy(ours))
    out = net(torch.from_numpy(x)).squeeze(-1)
    (out * torch.from_numpy(dg)).sum().backward()
    np.testing.assert_allclose(g, out.detach().numpy(), rtol=1e-5, atol=1e-6)
    for p, ours in zip(net.parameters(), grads, strict=True):
        assert ours.shape == p.shape and ours.dtype == np.float32
        np.testing.assert_allclose(ours, p.grad.numpy(), rtol=1e-5, atol=1e-6)


def test_adam_updates_like_torch_optim_adam_to_float32_rounding(rng):
    torch = pytest.importorskip("torch")
    from pacer_curate.phase import Adam

    params = [rng.normal(size=s).astype(np.float32) for s in ((16, 5), (16,))]
    theirs = [torch.nn.Parameter(torch.from_numpy(p.copy())) for p in params]
    ours, reference = Adam(params, lr=3e-3), torch.optim.Adam(theirs, lr=3e-3)
    for _ in range(100):  # gradients over eight orders of magnitude, as the ranking loss saturates
        grads = [(rng.normal(size=p.shape) * 10.0 ** rng.integers(-6, 2)).astype(np.float32) for p in params]
        ours.step(grads)
        for p, g in zip(theirs, grads, strict=True):
            p.grad = torch.from_numpy(g.copy())
        reference.step()
    for p, q in zip(params, theirs, strict=True):
        np.testing.assert_allclose(p, q.detach().numpy(), rtol=1e-5, atol=1e-6)


def test_learned_phase_is_seeded_and_does_not_depend_on_the_blas_or_scorer_thread_count(rng, monkeypatch):
    from threadpoolctl import threadpool_limits

    from pacer_curate import phase
    from pacer_curate.phase import ranking_scores

    state = rng.normal(size=(3000, 6)).cumsum(axis=0)
    episode = np.repeat(np.arange(10), 300)
    config = PhaseConfig(steps=20, pairs_per_step=1500)  # 3000 rows a step: two scorer blocks, one uneven
    first = ranking_scores(state, episode, config, seed=5, jobs=1)
    with threadpool_limits(limits=2):
        assert np.array_equal(ranking_scores(state, episode, config, seed=5, jobs=1), first)
    monkeypatch.setattr(phase, "SCORER_THREADS", 3)
    for jobs in (2, 3, None):  # the row blocks dealt to 2 or 3 threads
        assert np.array_equal(ranking_scores(state, episode, config, seed=5, jobs=jobs), first)
    assert not np.array_equal(ranking_scores(state, episode, config, seed=6), first)


def test_scorer_blocks_cover_every_row_once_in_any_number_of_threads(rng):
    from concurrent.futures import ThreadPoolExecutor

    from pacer_curate.phase import SCORER_BLOCK_ROWS, Scorer

    for rows in (5, SCORER_BLOCK_ROWS, 3 * SCORER_BLOCK_ROWS + 17):
        seen = np.zeros(rows, dtype=np.int64)
        for threads in (1, 2, 4):
            with ThreadPoolExecutor(threads - 1 or 1) as pool:
                scorer = Scorer([], pool=pool if threads > 1 else None, threads=threads)
                blocks: list[slice] = []
                scorer._each_block(blocks.append, rows)
            seen[:] = 0
            for r in blocks:
                seen[r] += 1
                assert r.stop - r.start >= min(rows, SCORER_BLOCK_ROWS)  # no short block: the floats keep
            assert (seen == 1).all()


def test_the_learned_phase_imports_no_torch():
    import subprocess
    import sys

    code = (
        "import sys, numpy as np\n"
        "from pacer_curate.config import PhaseConfig\n"
        "from pacer_curate.phase import estimate_phase\n"
        "state = np.random.default_rng(0).normal(size=(400, 3)).cumsum(axis=0)\n"
        "estimate_phase(state, np.repeat(np.arange(4), 100), PhaseConfig(method='learned', steps=5), 0)\n"
        "print(sorted(m for m in ('torch', 'lerobot', 'datasets') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
