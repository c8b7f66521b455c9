"""The regime benchmark: simulator ground truth, the batched trainer against torch, and the --quick run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from recipes.regimes.simulator import Regime, corrective_gain, make_demos, path_metrics, reference
from recipes.regimes.trainer import Job, train

REPO = Path(__file__).resolve().parents[2]


def test_simulator_plants_what_it_says_and_the_clean_command_is_the_operator_law() -> None:
    regime = Regime(n_demos=6, slips_per_demo=2, slip_length=10, corrupted_fraction=0.5, gain=3.0)
    d = make_demos(regime, seed=0)
    bad_demos = np.unique(d.episode_index[d.corrupted])
    assert len(bad_demos) == 3  # half of the demos slip
    assert d.corrupted.sum() == 3 * 2 * 10
    slip = d.action[d.corrupted] - d.clean_action[d.corrupted]
    np.testing.assert_allclose(np.linalg.norm(slip, axis=1), regime.slip_magnitude)
    np.testing.assert_array_equal(d.action[~d.corrupted], d.clean_action[~d.corrupted])
    # the clean command is v_ref + gain (p_ref - x) + noise: its corrective gain is the operator's
    assert corrective_gain(d.clean_action, d) == pytest.approx(-3.0, abs=0.1)
    # the state integrates the executed command
    same = d.episode_index[1:] == d.episode_index[:-1]
    np.testing.assert_allclose((d.state[1:] - d.state[:-1])[same], d.action[:-1][same] / 20.0, atol=1e-12)


@pytest.mark.parametrize("seed", [5, 6])
def test_differences_over_a_few_frames_recover_more_of_the_operators_gain(seed: int) -> None:
    """--gain-lag (not in the paper): the state deviations from the other demos' aligned states jitter from
    frame to frame, which attenuates a fit on first differences; over 3 frames the operator's correction
    grows and the jitter does not, so G comes closer to the operator's law (-gain I) and the labels keep
    more of its corrective gain."""
    from pacer_curate import CurationConfig
    from pacer_curate.consensus import state_consensus
    from pacer_curate.pipeline import curate
    from pacer_curate.ribbon import assign_bins
    from pacer_curate.trust import loo_statistics

    d = make_demos(Regime(), seed=seed)
    phase = d.frame_index / np.repeat(np.bincount(d.episode_index) - 1, np.bincount(d.episode_index))
    bins = assign_bins(phase, 96)
    stats = loo_statistics(d.action, bins, d.episode_index, 96)
    common = dict(align="nearest", gain_fit="difference", gain_ridge=0.01)

    def gain(lag: int) -> np.ndarray:
        con = state_consensus(d.action, d.state, bins, d.episode_index, 96, stats, gain_lag=lag, **common)
        assert con.gain is not None
        return con.gain

    true = -Regime().gain * np.eye(2)
    first, lagged = gain(1), gain(3)
    assert np.linalg.norm(lagged - true) < 0.8 * np.linalg.norm(first - true)
    assert np.trace(lagged) < np.trace(first) < 0  # less attenuated, same sign

    def retained(lag: int) -> float:
        cfg = CurationConfig(phase={"method": "time"}, gain_lag=lag)
        r = curate(d.state, d.action, d.episode_index, cfg, frame_index=d.frame_index)
        return corrective_gain(r.target, d) / corrective_gain(d.clean_action, d)  # on slip-free frames

    assert retained(3) > retained(1)


def test_fixed_and_outward_slip_directions() -> None:
    d = make_demos(Regime(n_demos=4, slip_direction="fixed"), seed=1)
    bias = d.action[d.corrupted] - d.clean_action[d.corrupted]
    assert np.allclose(bias, bias[0])
    d = make_demos(Regime(n_demos=4, slip_direction="outward"), seed=1)
    starts = np.flatnonzero(d.corrupted & ~np.r_[False, d.corrupted[:-1]])
    bias = d.action[starts] - d.clean_action[starts]
    radial = d.reference[starts] / np.linalg.norm(d.reference[starts], axis=1, keepdims=True)
    assert np.all(np.sum(bias * radial, axis=1) > 0.99 * 0.15)


def test_path_metrics_measure_distance_and_progress() -> None:
    u = np.linspace(0, 1, 200)
    on = reference(u, 2)
    m = path_metrics(on[None], 2)
    assert m["dev"].max() < 1e-3 and m["progress"][0, -1] > 0.99
    off = on * 1.1  # 1.5 cm outside the 0.15 m circle
    assert path_metrics(off[None], 2)["dev"][0, 50] == pytest.approx(0.015, abs=1e-3)


def test_batched_training_equals_separate_torch_models() -> None:
    """Two models in one batch == two torch.nn MLPs trained with torch.optim.Adam and clip_grad_norm_."""
    rng = np.random.default_rng(0)
    jobs = [
        Job(
            rng.normal(size=(40, 3)),
            rng.normal(size=(40, 2)),
            rng.uniform(size=40),
            rng.normal(size=(40, 2)),
            s,
        )
        for s in (5, 6)
    ]
    batched = train(jobs, (3,), batch=None)[3]
    for k, job in enumerate(jobs):
        net = torch.nn.Sequential(
            torch.nn.Linear(3, 128),
            torch.nn.ReLU(),
            torch.nn.Linear(128, 128),
            torch.nn.ReLU(),
            torch.nn.Linear(128, 2),
        )
        start = train([job], (0,), batch=None)[0]  # the initial weights of this seed
        with torch.no_grad():
            for layer, (w, b) in zip(
                net[::2], zip(start.params[::2], start.params[1::2], strict=True), strict=True
            ):
                layer.weight.copy_(torch.from_numpy(w[0].T))
                layer.bias.copy_(torch.from_numpy(b[0, 0]))
        opt = torch.optim.Adam(net.parameters(), lr=1e-3)
        x = torch.from_numpy(((job.state - start.x_mean[0]) / start.x_std[0]).astype(np.float32))
        y = torch.from_numpy(((job.label - start.a_mean[0]) / start.a_std[0]).astype(np.float32))
        w = torch.from_numpy(job.weight.astype(np.float32))
        for _ in range(3):
            loss = (w * torch.nn.functional.huber_loss(net(x), y, reduction="none").mean(-1)).mean()
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()
        np.testing.assert_allclose(net[4].weight.detach().numpy().T, batched.params[4][k], atol=1e-5)
        np.testing.assert_allclose(net[0].bias.detach().numpy(), batched.params[1][k, 0], atol=1e-5)


def test_a_models_training_does_not_depend_on_the_other_rows_and_seeds_of_the_run() -> None:
    rng = np.random.default_rng(1)

    def job(seed: int) -> Job:
        return Job(
            rng.normal(size=(30, 3)), rng.normal(size=(30, 2)), np.ones(30), rng.normal(size=(30, 2)), seed
        )

    alone, other_row, other_seed = job(7), job(7), job(8)
    solo = train([alone], (5,), batch=16)[5]
    shared = train([other_seed, other_row, alone], (5,), batch=16)[5]
    for p_solo, p_shared in zip(solo.params, shared.params, strict=True):
        np.testing.assert_array_equal(p_solo[0], p_shared[2])


@pytest.mark.slow
def test_seed_agreement_counts_the_paired_seeds_on_which_a_row_beats_bc() -> None:
    from recipes.regimes.grid import CellResult
    from recipes.regimes.report import agreement_lines, seed_wins

    rows = ("BC", "PACER (recovery)", "PACER (paper)", "Oracle (clean command)")
    rmse = np.array([[1.0, 1.0, 1.0], [0.5, 1.5, 0.9], [2.0, 2.0, 0.5], [0.1, 0.1, 0.1]])
    cell = CellResult(Regime("base"), (0, 1, 2), rows, rmse={250: rmse})
    assert [seed_wins(cell, 250, r) for r in rows] == [0, 2, 1, 3]  # a tie with BC is not a win
    lines = agreement_lines([cell], (250,))
    assert lines[0] == (
        "- 250 steps: the Oracle (clean command) row beats BC on all 3 seeds in 1/1 cells; "
        "PACER (recovery): 0/1; PACER (paper): 0/1."
    )
    assert lines[-1] == "| base | 2/3 | 1/3 | 3/3 |"


def test_every_row_set_names_its_rows_once_and_builds_valid_configs() -> None:
    from recipes.regimes.grid import ROW_SETS, ROWS

    assert ROW_SETS["report"] is ROWS
    for rows in ROW_SETS.values():
        assert len({r.name for r in rows}) == len(rows) and rows[0].name == "BC"
        for r in rows:
            if r.kind not in ("bc", "oracle", "oracle_frames"):
                assert r.config().phase.method == "time"  # validated on construction


def test_earlier_tuning_sets_repair_with_the_trust_of_their_own_row() -> None:
    """Rows of the runs made before --repair-deadzone existed repair with w_r = w (z0_r = each row's z0)."""
    from recipes.regimes.grid import ROW_SETS

    for name in ("dead-zone", "dead-zone-validation"):
        for r in ROW_SETS[name]:
            if r.kind not in ("bc", "oracle", "oracle_frames"):
                cfg = r.config()
                assert cfg.repair_deadzone == cfg.z_deadzone, (name, r.name)
    paper = next(r for r in ROW_SETS["dead-zone"] if r.name == "PACER (paper)")
    assert paper.overrides == ()  # the paper preset is left as it is


def test_tuning_sets_keep_the_gain_fit_and_repair_cutoff_of_their_time() -> None:
    """Every tuning set ran before the repair got its own detrending window (2026-12-24): the two of that
    day with the repair against the consensus (repair_detrend = False), the others before the repair
    stopped using the trust's detrended residual (repair_detrend = True, repair_detrend_window = 0) unless
    a row sets them; all but those four before the lagged fit of G and the repair's own cutoff too
    (gain_lag = 1, repair_tukey_c = 4.685); the report's default row
    has today's defaults and the rows of HISTORY the earlier ones."""
    from pacer_curate import CurationConfig
    from recipes.regimes.grid import HISTORY, ROW_SETS, ROWS

    now = CurationConfig()
    for name, rows in ROW_SETS.items():
        if name in ("report", "history", "targets"):  # not tuning sets: today's defaults
            continue
        window_sets = ("repair-window", "repair-window-validation")
        lagged = name in ("few-demos", "detrend-validation", *window_sets)
        for r in rows:
            if r.kind in ("bc", "oracle", "oracle_frames") or r.preset == "paper":
                continue
            own = dict(r.overrides)
            cfg = r.config()
            own_window = own.get("repair_detrend_window", 121 if name in window_sets else 0)
            assert cfg.repair_detrend == own.get("repair_detrend", name not in window_sets), (name, r.name)
            assert cfg.repair_detrend_window == own_window, (name, r.name)
            assert cfg.gain_lag == own.get("gain_lag", now.gain_lag if lagged else 1), (name, r.name)
            assert cfg.repair_tukey_c == own.get("repair_tukey_c", now.repair_tukey_c if lagged else 4.685)
    by_name = {r.name: r.config() for r in (*ROWS, *HISTORY)}
    assert by_name["PACER (recovery)"] == CurationConfig(phase=by_name["PACER (recovery)"].phase)
    assert (now.repair_detrend, now.repair_detrend_window) == (True, 121)
    detrended = by_name["recovery, repair detrended"]
    assert (detrended.repair_detrend, detrended.repair_detrend_window) == (True, 0)
    assert not by_name["recovery, repair against the consensus"].repair_detrend  # 2026-12-17 to 12-24
    before = by_name["recovery, first differences, repair c 4.685"]
    assert (before.gain_lag, before.repair_tukey_c, before.repair_detrend) == (1, 4.685, True)


def test_rows_given_position_targets_curate_them_and_train_on_the_velocities_they_imply() -> None:
    """--rows targets: the curation is given x + a / fps; with --action-frame auto the default compares
    a / fps and its labels, turned back into velocities, are the velocity rows' (to the eps of z); compared
    as recorded, they are not."""
    from recipes.regimes.grid import TARGET_ROWS, labels_for

    demos = make_demos(Regime("tiny", n_demos=5), seed=0)
    by_name = {r.name: labels_for(r, demos, {}, None, "k") for r in TARGET_ROWS}
    velocity, targets = by_name["PACER (recovery)"], by_name["PACER (recovery), targets"]
    scale = np.abs(demos.action).mean()
    assert np.abs(targets["label"] - velocity["label"]).max() < 0.05 * scale
    np.testing.assert_array_equal(targets["weight"], velocity["weight"])
    as_recorded = by_name["recovery, targets as recorded"]["label"]
    assert np.abs(as_recorded - velocity["label"]).mean() > 0.05 * scale
    paper, paper_targets = by_name["PACER (paper)"]["label"], by_name["PACER (paper), targets"]["label"]
    assert np.abs(paper_targets - paper).mean() > 0.05 * scale  # the paper preset compares them as recorded


def test_pacer_rows_train_with_the_weights_the_policy_would_use() -> None:
    """ "pacer" rows: unit weights on the default's y* (as --policy.type=pacer with use_weights unset), w on
    the paper's; "curated" rows always w; earlier tuning sets keep the weighted loss of their time."""
    from recipes.regimes.grid import ROW_SETS, ROWS, labels_for

    demos = make_demos(Regime("tiny", n_demos=5), seed=0)
    by_name = {r.name: r for r in ROWS}
    cache: dict = {}
    default = labels_for(by_name["PACER (recovery)"], demos, cache, None, "k")
    weighted = labels_for(by_name["recovery, weighted loss"], demos, cache, None, "k")
    paper = labels_for(by_name["PACER (paper)"], demos, cache, None, "k")
    np.testing.assert_array_equal(default["label"], weighted["label"])
    assert np.all(default["weight"] == 1.0) and weighted["weight"].min() < 0.5
    np.testing.assert_array_equal(paper["weight"], paper["w"])
    assert paper["weight"].min() < 0.5
    for name in ("repair-strength", "repair-only-validation", "dead-zone", "dead-zone-validation"):
        assert all(r.kind != "pacer" for r in ROW_SETS[name]), name


def test_quick_run_writes_the_report_and_heat_map(tmp_path) -> None:
    out, raw = tmp_path / "regimes.md", tmp_path / "regimes.json"
    cmd = [
        sys.executable,
        "-m",
        "recipes.regimes",
        "--quick",
        "--jobs",
        "1",
        "--out",
        str(out),
        "--json",
        str(raw),
        "--cache",
        str(tmp_path / "cache"),
    ]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    text = out.read_text()
    for needle in (
        "| BC |",
        "PACER (paper)",
        "PACER (recovery)",
        "Machine:",
        "Command:",
        "AUROC",
        "Held out",
        "Seed agreement",
    ):
        assert needle in text
    assert out.with_suffix(".png").stat().st_size > 1000
    cells = json.loads(raw.read_text())["cells"]
    assert {c["regime"]["name"] for c in cells} == {"base", "7-D"}
    rmse = np.asarray(cells[0]["rmse"]["60"])
    assert np.isfinite(rmse).all() and (rmse > 0).all()


def test_rows_with_the_same_labels_and_weights_share_one_model(monkeypatch) -> None:
    """A row whose labels and weights equal another's on a seed (the trust-only ablations under unit
    weights) is not trained again: it gets that row's model, hence its numbers."""
    from recipes.regimes import grid

    trained: list[int] = []
    real_train = grid.train

    def counting_train(jobs, budgets, **kw):
        trained.append(len(jobs))
        return real_train(jobs, budgets, **kw)

    monkeypatch.setattr(grid, "train", counting_train)
    rows = (grid.Row("BC", "bc"), grid.Row("BC again", "bc"), grid.Row("Oracle", "oracle"))
    res = grid.run_cell(Regime(n_demos=3), rows, (0, 1), budgets=(5,), n_rollouts=1, horizon=20)
    assert trained == [4]  # 3 rows x 2 seeds, of which 2 (BC again) are BC's models
    np.testing.assert_array_equal(res.rmse[5][1], res.rmse[5][0])
    assert not np.array_equal(res.rmse[5][2], res.rmse[5][0])


def test_a_cell_run_seed_by_seed_and_merged_equals_one_run_of_every_seed() -> None:
    """The grid's work units are (cell, seed) (two processes stay busy to the end): merging them gives
    the numbers, seeds and label quality of one run of the cell."""
    from recipes.regimes import grid
    from recipes.regimes.__main__ import run_grid

    rows = (grid.Row("BC", "bc"), grid.ROWS[3], grid.Row("Oracle", "oracle"))
    kw = dict(budgets=(5, 10), n_rollouts=1, horizon=20)
    cell = Regime(n_demos=4)
    whole = grid.run_cell(cell, rows, (0, 1), **kw)
    merged = grid.CellResult.from_json(run_grid([cell], rows, (0, 1), 1, kw)[0])
    assert merged.seeds == (0, 1) and merged.rows == whole.rows
    for b in (5, 10):
        np.testing.assert_array_equal(merged.rmse[b], whole.rmse[b])
        np.testing.assert_array_equal(merged.max_dev[b], whole.max_dev[b])
    assert json.dumps(merged.quality) == json.dumps(whole.quality)  # NaN (BC's precision) included
    with pytest.raises(ValueError, match="same cell"):
        grid.CellResult.merge([whole, grid.run_cell(Regime(n_demos=5), rows, (0,), **kw)])


def test_a_run_of_the_slip_free_cell_alone_still_writes_its_tables(tmp_path) -> None:
    """``--cells 'no slips'`` (the do-no-harm check on many seeds) gets its ratio, agreement and label
    tables, without acceptance lines (the cell is outside the acceptance count)."""
    from recipes.regimes import grid
    from recipes.regimes.write import write_report

    rows = (grid.Row("BC", "bc"), grid.ROWS[3], grid.Row("Oracle (clean command)", "oracle"))
    cell = grid.run_cell(
        Regime("no slips", n_demos=3, corrupted_fraction=0.0),
        rows,
        (0, 1),
        budgets=(5,),
        n_rollouts=1,
        horizon=20,
    )
    out = tmp_path / "sanity.md"
    write_report(
        [cell], {}, out, rows=rows, budgets=(5,), seeds=(0, 1), command="x", wall=1.0, grid_seconds=1.0
    )
    text = out.read_text()
    for needle in ("## RMSE / BC, 5 steps", "| no slips |", "## Seed agreement", "Slip-free sanity cell"):
        assert needle in text
    assert "geometric mean" not in text and "target" not in text
    assert out.with_suffix(".png").stat().st_size > 1000
