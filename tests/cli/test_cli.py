"""End-to-end tests of `pacer-curate IN OUT` on tiny datasets from LeRobotDataset.create (real engine)."""

from __future__ import annotations

import hashlib
import json
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from _cli_utils import (
    FAST,
    VIDEO_KEY,
    curation_record,
    data_table,
    make_dataset,
    run_cli,
    tree_hash,
    write_v21_dataset,
)

from pacer_curate import dataset_io
from pacer_curate.cli import curate_app
from pacer_curate.config import CurationConfig

NEW = ("pacer.phase", "pacer.weight", "pacer.action")


@pytest.fixture(scope="module")
def base_in(tmp_path_factory):
    """4 episodes, nested state names, a ground-truth column and an environment state (for ACT)."""
    return make_dataset(
        tmp_path_factory.mktemp("base") / "in", corrupted=True, environment_state=True, state_names="nested"
    )


@pytest.fixture(scope="module")
def base_out(base_in, tmp_path_factory):
    before = tree_hash(base_in)
    out = tmp_path_factory.mktemp("base_out") / "out"
    assert run_cli([base_in, out, *FAST]) == 0
    assert tree_hash(base_in) == before, "the input dataset was modified"
    return out


def _lerobot(root):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset("test/pacer_out", root=root)


def test_output_opens_with_lerobot_and_keeps_every_original_column(base_in, base_out):
    ds_in, ds_out = _lerobot(base_in), _lerobot(base_out)
    assert ds_out.num_frames == ds_in.num_frames
    assert ds_out.num_episodes == ds_in.num_episodes
    for key in ("dataset_from_index", "dataset_to_index", "length", "tasks"):
        assert list(ds_out.meta.episodes[key]) == list(ds_in.meta.episodes[key])
    original, curated = data_table(base_in), data_table(base_out)
    for name in original.column_names:
        assert curated.column(name).equals(original.column(name)), name
    assert set(curated.column_names) == set(original.column_names) | set(NEW)
    for key, ft in ds_in.features.items():
        assert ds_out.features[key] == ft
    action_ft = ds_in.features["action"]
    assert ds_out.features["pacer.action"] == {**action_ft, "dtype": "float32"}
    assert ds_out.meta.tasks.equals(ds_in.meta.tasks)
    item = ds_out[3]
    assert item["pacer.action"].shape == item["action"].shape


def test_new_columns_have_valid_ranges_and_stats(base_out):
    table = data_table(base_out)
    phase = table.column("pacer.phase").to_numpy()
    weight = table.column("pacer.weight").to_numpy()
    assert table.schema.field("pacer.weight").type == pa.float32()
    assert phase.min() >= 0.0 and phase.max() <= 1.0
    w_min = CurationConfig().w_min
    assert weight.min() >= np.float32(w_min) - 1e-7 and weight.max() <= 1.0
    assert weight.min() < 1.0, "the planted corruptions should lower some trust"
    stats = json.loads((base_out / "meta" / "stats.json").read_text())
    for key in NEW:
        assert {"min", "max", "mean", "std", "count", "q01", "q99"} <= set(stats[key]), key
    assert stats["pacer.weight"]["count"] == [len(weight)]
    np.testing.assert_allclose(stats["pacer.weight"]["mean"], [weight.mean()], rtol=1e-5)
    assert len(stats["pacer.action"]["mean"]) == 2
    episodes = pq.read_table(next((base_out / "meta" / "episodes").glob("*/*.parquet")))
    assert "stats/pacer.weight/mean" in episodes.column_names


def test_ribbon_and_run_record_are_written(base_in, base_out):
    ribbon = pq.read_table(base_out / "meta" / "pacer" / "ribbon.parquet").to_pandas()
    assert {"group", "bin", "alpha_a", "beta_a", "mad"} <= set(ribbon.columns)
    assert ribbon["bin"].max() < 12  # --bins 12
    record = curation_record(base_out)
    assert record["tool"]["name"] == "pacer-curate"
    assert record["input"]["codebase_version"] == "v3.0"
    assert record["input"]["fingerprint_sha256"] == dataset_io.fingerprint(base_in)
    assert record["hyperparameters"]["bins"] == 12 and record["hyperparameters"]["phase"]["steps"] == 30
    assert record["seed"] == 0
    assert record["action_frame"] == {"0": "absolute"}  # velocities: curated as recorded
    assert {"read", "phase", "ribbon", "trust", "repair", "write", "total"} <= set(record["timings_s"])
    assert len(record["episodes"]) == 4
    assert {"frames", "mean_weight", "frac_low_weight"} <= set(record["episodes"][0])
    assert sum(e["frames"] for e in record["episodes"]) == record["summary"]["frames"]
    assert 0.0 <= record["detection"]["auroc"] <= 1.0  # the input has ground_truth.corrupted


def test_position_target_actions_are_curated_as_steps_from_the_state_and_the_run_says_so(tmp_path, capsys):
    src = make_dataset(tmp_path / "in", position_targets=True)
    assert run_cli([src, tmp_path / "out", *[a for a in FAST if a != "--quiet"]]) == 0
    assert "holds position targets of 'observation.state'" in capsys.readouterr().err
    record = curation_record(tmp_path / "out")
    assert record["action_frame"] == {"0": "delta"}
    assert record["hyperparameters"]["action_frame"] == "auto"
    table = data_table(tmp_path / "out")
    action, target = (np.asarray(table.column(c).to_pylist()) for c in ("action", "pacer.action"))
    assert np.abs(target - action).mean() < 0.1 * np.abs(action).mean()  # targets, not steps a - x


def test_run_record_says_how_far_the_written_labels_are_from_the_recorded_actions(base_out):
    table = data_table(base_out)
    action = np.asarray(table.column("action").to_pylist(), dtype=np.float64)
    target = np.asarray(table.column("pacer.action").to_pylist(), dtype=np.float64)
    weight = np.asarray(table.column("pacer.weight").to_pylist(), dtype=np.float64).ravel()
    summary = curation_record(base_out)["summary"]
    change = np.linalg.norm(target - action, axis=1) / np.linalg.norm(action, axis=1).mean()
    assert change.max() > 0.0, "the planted corruptions should be repaired"
    trusted = weight >= summary["high_weight_threshold"]
    assert summary["label_change"] == pytest.approx(change.mean(), rel=1e-4)  # the columns are float32
    assert summary["label_change_trusted"] == pytest.approx(change[trusted].mean(), rel=1e-3, abs=1e-6)
    moved = change > summary["label_moved_threshold"]
    assert summary["frac_labels_moved"] == pytest.approx(moved.mean(), abs=2 / len(change))
    episode = np.asarray(table.column("episode_index").to_pylist())
    for e in curation_record(base_out)["episodes"]:
        mine = change[episode == e["episode_index"]].mean()
        assert e["label_change"] == pytest.approx(mine, rel=1e-3, abs=1e-6), e["episode_index"]


def test_same_seed_gives_identical_parquet_contents(base_in, base_out, tmp_path):
    again = tmp_path / "again"
    assert run_cli([base_in, again, *FAST]) == 0
    assert data_table(again).equals(data_table(base_out))
    ribbon = "meta/pacer/ribbon.parquet"
    assert pq.read_table(again / ribbon).equals(pq.read_table(base_out / ribbon))


def test_injected_failure_mid_write_leaves_no_output(base_in, tmp_path, monkeypatch, capsys):
    def fail(*args, **kwargs):
        raise RuntimeError("disk full (injected)")

    monkeypatch.setattr(dataset_io, "carry_videos", fail)  # called after the data files are written
    out = tmp_path / "out"
    assert run_cli([base_in, out, *FAST]) == 1
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []  # no temporary directory left behind
    err = capsys.readouterr().err
    assert "disk full (injected)" in err and "Traceback" not in err

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(dataset_io, "carry_videos", interrupt)
    assert run_cli([base_in, out, *FAST]) == 130
    assert list(tmp_path.iterdir()) == []


def test_unsafe_outputs_are_refused_and_overwrite_replaces(base_in, base_out, tmp_path, capsys):
    assert run_cli([base_in, base_in, *FAST]) == 1
    assert run_cli([base_in, base_in / "sub", *FAST]) == 1
    assert not (base_in / "sub").exists()
    out = tmp_path / "out"
    (out / "meta").mkdir(parents=True)
    (out / "meta" / "info.json").write_text("{}")  # an earlier output
    (out / "stale.txt").write_text("x")
    assert run_cli([base_in, out, *FAST]) == 1
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(lines) == 3 and "--overwrite" in lines[-1]
    assert run_cli([base_in, out, *FAST, "--overwrite"]) == 0
    assert not (out / "stale.txt").exists()
    assert data_table(out).equals(data_table(base_out))


def test_replace_action_writes_repaired_labels_into_action(base_in, base_out, tmp_path):
    out = tmp_path / "replaced"
    assert run_cli([base_in, out, *FAST, "--replace-action"]) == 0
    table, original = data_table(out), data_table(base_in)
    assert table.column("pacer.action_raw").equals(original.column("action"))
    assert table.column("action").equals(table.column("pacer.action"))
    assert table.schema.field("action").type == original.schema.field("action").type
    assert not table.column("action").equals(original.column("action"))
    ds = _lerobot(out)
    assert ds.features["pacer.action_raw"] == _lerobot(base_in).features["action"]
    stats = ds.meta.stats
    target = np.stack(table.column("pacer.action").to_numpy(zero_copy_only=False))
    np.testing.assert_allclose(stats["action"]["mean"], target.mean(axis=0), rtol=1e-5)
    assert curation_record(out)["replace_action"] is True


@pytest.mark.slow
def test_replace_action_output_trains_a_stock_lerobot_policy(base_in, tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    out = tmp_path / "replaced"
    assert run_cli([base_in, out, *FAST, "--replace-action"]) == 0
    train = Path(sys.executable).with_name("lerobot-train")
    args = [
        str(train),
        "--dataset.repo_id=local/pacer_replaced",
        f"--dataset.root={out}",
        "--policy.type=act",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--policy.dim_model=16",
        "--policy.n_heads=2",
        "--policy.dim_feedforward=32",
        "--policy.n_encoder_layers=1",
        "--policy.n_decoder_layers=1",
        "--policy.chunk_size=4",
        "--policy.n_action_steps=4",
        "--policy.use_vae=false",
        "--steps=2",
        "--batch_size=4",
        "--num_workers=0",
        "--save_checkpoint=false",
        "--log_freq=1",
        "--wandb.enable=false",
        f"--output_dir={tmp_path / 'train'}",
    ]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "WANDB_MODE": "offline"}
    proc = subprocess.run(args, capture_output=True, text=True, env=env, timeout=600, cwd=tmp_path)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-3000:]
    assert "step:2" in log and "End of training" in log


@pytest.fixture(scope="module")
def video_in(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("video") / "in", n_episodes=3, video=True)


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_videos_arrive_byte_identical(video_in, tmp_path):
    out = tmp_path / "out"
    assert run_cli([video_in, out, *FAST]) == 0
    sources = sorted((video_in / "videos").rglob("*.mp4"))
    assert sources
    for src in sources:
        assert _sha(out / src.relative_to(video_in)) == _sha(src)
    ds = _lerobot(out)
    assert ds.meta.video_keys == [VIDEO_KEY]
    frame = ds[0]
    assert frame[VIDEO_KEY].shape == (3, 32, 32)  # decodes from the carried file
    assert curation_record(out)["videos"]["missing"] == []


def test_missing_videos_give_a_warning_not_a_failure(video_in, tmp_path, capsys):
    src = tmp_path / "in"
    shutil.copytree(video_in, src)
    shutil.rmtree(src / "videos")
    out = tmp_path / "out"
    assert run_cli([src, out, *FAST, "--videos", "keep"]) == 0  # the default drops them: tests/io
    assert "warning: video" in capsys.readouterr().err
    assert curation_record(out)["videos"]["missing"] == [f"videos/{VIDEO_KEY}/chunk-000/file-000.mp4"]
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

    meta = LeRobotDatasetMetadata("test/pacer_out", root=out)  # LeRobotDataset itself would fetch the videos
    assert meta.video_keys == [VIDEO_KEY] and "pacer.weight" in meta.stats
    assert data_table(out).num_rows == data_table(video_in).num_rows


def test_v21_dataset_is_curated_into_v30(tmp_path):
    src = write_v21_dataset(tmp_path / "v21", n_episodes=4, video=True)
    before = tree_hash(src)
    out = tmp_path / "out"
    assert run_cli([src, out, *FAST]) == 0
    assert tree_hash(src) == before
    record = curation_record(out)
    assert record["input"]["codebase_version"] == "v2.1"
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    ds = _lerobot(out)
    lengths = [
        json.loads(line)["length"] for line in (src / "meta" / "episodes.jsonl").read_text().splitlines()
    ]
    assert ds.num_frames == sum(lengths) and ds.num_episodes == 4
    assert list(ds.meta.episodes["length"]) == lengths
    for i in range(4):
        old = src / f"videos/chunk-000/{VIDEO_KEY}/episode_{i:06d}.mp4"
        assert _sha(out / f"videos/{VIDEO_KEY}/chunk-000/file-{i:03d}.mp4") == _sha(old)
    assert ds.features["action"]["names"] == {"motors": ["v0", "v1"]}
    assert "pacer.weight" in ds.meta.stats


def test_per_task_consensus_differs_from_pooled(tmp_path):
    src = make_dataset(tmp_path / "multi", n_episodes=3, tasks=2, data_files_size_in_mb=1e-6)
    per_task, pooled = tmp_path / "per_task", tmp_path / "pooled"
    assert run_cli([src, per_task, *FAST]) == 0
    files = sorted(p.relative_to(src) for p in (src / "data").rglob("*.parquet"))
    assert (
        len(files) > 1
        and sorted(p.relative_to(per_task) for p in (per_task / "data").rglob("*.parquet")) == files
    )
    assert _lerobot(per_task).num_frames == _lerobot(src).num_frames
    assert run_cli([src, pooled, *FAST, "--pool-tasks"]) == 0
    ribbon = "meta/pacer/ribbon.parquet"
    assert sorted(set(pq.read_table(per_task / ribbon).column("group").to_pylist())) == [0, 1]
    assert set(pq.read_table(pooled / ribbon).column("group").to_pylist()) == {-1}
    w_task = data_table(per_task).column("pacer.weight").to_numpy()
    w_pool = data_table(pooled).column("pacer.weight").to_numpy()
    assert np.abs(w_task - w_pool).max() > 0.05
    assert curation_record(pooled)["pool_tasks"] is True
    assert {e["task_index"] for e in curation_record(per_task)["episodes"]} == {0, 1}


def _error_lines(capsys) -> list[str]:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return [line for line in err.splitlines() if line.startswith("error:")]


def test_bad_inputs_give_one_line_errors(base_in, tmp_path, capsys):
    cases = {}
    cases["does not exist"] = [tmp_path / "missing", tmp_path / "o1"]
    (tmp_path / "plain").mkdir()
    cases["not a LeRobot dataset"] = [tmp_path / "plain", tmp_path / "o2"]
    old = tmp_path / "old" / "meta"
    old.mkdir(parents=True)
    (old / "info.json").write_text(json.dumps({"codebase_version": "v2.0"}))
    cases["supported versions are v2.1, v3.0"] = [tmp_path / "old", tmp_path / "o3"]
    cases["float vector features present: observation.state, action"] = [
        base_in,
        tmp_path / "o4",
        "--state-key",
        "observation.joints",
    ]
    one = write_v21_dataset(tmp_path / "one", n_episodes=1)
    cases["needs >= 2"] = [one, tmp_path / "o5"]

    nan = tmp_path / "nan"
    shutil.copytree(base_in, nan)
    data_path = next((nan / "data").glob("*/*.parquet"))
    table = pq.read_table(data_path)
    action = np.stack(table.column("action").to_numpy(zero_copy_only=False)).astype(np.float32)
    action[7, 1] = np.nan
    flat = pa.FixedSizeListArray.from_arrays(pa.array(action.reshape(-1)), action.shape[1])
    pq.write_table(table.set_column(table.column_names.index("action"), "action", flat), data_path)
    cases["NaN/inf"] = [nan, tmp_path / "o6"]

    zero = tmp_path / "zero"  # an episode entry with no rows in data/
    shutil.copytree(base_in, zero)
    ep_path = next((zero / "meta" / "episodes").glob("*/*.parquet"))
    episodes = pq.read_table(ep_path)
    extra = episodes.slice(episodes.num_rows - 1, 1)
    end = extra.column("dataset_to_index")[0].as_py()
    for name, value in [("episode_index", episodes.num_rows), ("length", 0), ("dataset_from_index", end)]:
        column = pa.array([value], type=extra.schema.field(name).type)
        extra = extra.set_column(extra.column_names.index(name), name, column)
    pq.write_table(pa.concat_tables([episodes, extra]), ep_path)
    cases["zero frames"] = [zero, tmp_path / "o7"]

    for expected, args in cases.items():
        assert run_cli([*args, *FAST]) == 1, expected
        lines = _error_lines(capsys)
        assert len(lines) == 1 and expected in lines[0], (expected, lines)
        assert not args[1].exists()


def test_an_episode_length_that_the_rows_contradict_is_repaired_with_a_warning(base_in, tmp_path, capsys):
    wrong = tmp_path / "wrong"
    shutil.copytree(base_in, wrong)
    ep_path = next((wrong / "meta" / "episodes").glob("*/*.parquet"))
    episodes = pq.read_table(ep_path)
    lengths = episodes.column("length").to_pylist()
    lengths[2] = 0
    pq.write_table(
        episodes.set_column(episodes.column_names.index("length"), "length", pa.array(lengths)), ep_path
    )
    assert run_cli([wrong, tmp_path / "out", *FAST]) == 0
    assert "length" in capsys.readouterr().err
    assert (
        curation_record(tmp_path / "out")["episodes"][2]["frames"]
        == pq.read_table(next((base_in / "meta" / "episodes").glob("*/*.parquet")))
        .column("length")[2]
        .as_py()
    )


def test_debug_shows_the_traceback(tmp_path):
    with pytest.raises(dataset_io.DatasetError):
        run_cli([tmp_path / "missing", tmp_path / "out", "--debug"])


def test_repo_ids_resolve_under_root_and_out_root(base_in, tmp_path):
    home = tmp_path / "home"
    shutil.copytree(base_in, home / "me" / "raw")
    assert run_cli(["me/raw", "me/curated", "--root", home, "--out-root", tmp_path / "outs", *FAST]) == 0
    assert (tmp_path / "outs" / "me" / "curated" / "meta" / "info.json").is_file()


def test_repo_ids_default_to_hf_lerobot_home(base_in, tmp_path, monkeypatch):
    import lerobot.utils.constants as constants

    monkeypatch.setattr(constants, "HF_LEROBOT_HOME", tmp_path)
    shutil.copytree(base_in, tmp_path / "me" / "raw")
    assert run_cli(["me/raw", "me/curated", *FAST]) == 0
    assert (tmp_path / "me" / "curated" / "meta" / "pacer" / "curation.json").is_file()


OLD_OPTIONS = {  # every engine option of the CLI before the redesign (issue 15), with its default then
    "--bins": 96, "--tukey-c": 4.685, "--w-min": 0.02, "--eps": 1e-6, "--z-score": "paper",
    "--residual": "raw", "--lambda-debias": 0.5, "--rho-0": 0.5, "--eta-0": 0.5, "--kappa": 0.0,
    "--tangent": "auto",
    "--no-support-bins": "keep", "--leave-one-out": True, "--seed": 0, "--phase-method": "learned",
    "--phase-normalise": "global", "--phase-horizon": None, "--phase-margin": 1.0, "--phase-hidden": 64,
    "--phase-steps": 400, "--phase-pairs": 2048, "--phase-lr": 3e-3,
}  # fmt: skip


def _command_options() -> dict[str, object]:
    import typer.main

    return {p.opts[0]: p for p in typer.main.get_command(curate_app).params if p.opts}


def test_every_declared_hyperparameter_is_an_option_with_its_declared_default():
    from pacer_curate.config import iter_params

    options = _command_options()
    specs = list(iter_params())
    for spec in specs:
        assert spec.option in options, spec.path
        assert options[spec.option].default == spec.default, spec.path
    defaults = CurationConfig().to_dict()
    assert len(specs) == len(defaults) - 1 + len(defaults["phase"])  # 'phase' itself is a nested config


def test_every_option_of_the_old_cli_keeps_its_name_and_paper_default():
    options = _command_options()
    paper = CurationConfig.from_preset("paper")
    from pacer_curate.config import iter_params

    by_option = {spec.option: spec.path for spec in iter_params()}
    for option, default in OLD_OPTIONS.items():
        assert option in options, option
        head, _, leaf = by_option[option].rpartition(".")
        assert getattr(getattr(paper, head) if head else paper, leaf) == default, option


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("--bins", "0"),
        ("--tukey-c", "inf"),
        ("--phase-steps", "0"),
        ("--phase-pairs", "0"),
        ("--phase-hidden", "0"),
        ("--phase-lr", "1e6"),
        ("--seed", "-1"),
        ("--seed", str(2**70)),
        ("--kappa", "1"),
        ("--preset", "nope"),
    ],
)
def test_degenerate_option_values_are_refused_naming_the_option(base_in, tmp_path, capsys, option, value):
    assert run_cli([base_in, tmp_path / "out", option, value, "--quiet"]) != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and option in err, err
    assert not (tmp_path / "out").exists()


def test_preset_paper_and_explicit_options_compose(base_in, tmp_path):
    out = tmp_path / "out"
    assert run_cli([base_in, out, *FAST, "--preset", "paper", "--z-score", "centred"]) == 0
    hyper = curation_record(out)["hyperparameters"]
    assert hyper["z_score"] == "centred" and hyper["bins"] == 12 and hyper["phase"]["steps"] == 30
    again = tmp_path / "again"
    assert run_cli([base_in, again, "--config", out / "meta" / "pacer" / "curation.json", "--quiet"]) == 0
    assert curation_record(again)["hyperparameters"] == hyper
    assert data_table(again).column("pacer.weight").equals(data_table(out).column("pacer.weight"))


def test_docs_cli_options_table_is_generated_from_the_declarations():
    from pathlib import Path

    from pacer_curate.config import options_markdown

    doc = (Path(__file__).resolve().parents[2] / "docs" / "cli.md").read_text()
    begin, end = "<!-- options:begin (make docs) -->\n", "<!-- options:end -->"
    assert doc[doc.index(begin) + len(begin) : doc.index(end)] == options_markdown(), "run `make docs`"


def test_help_explains_commands_and_paper_symbols(capsys):
    assert run_cli(["--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for word in ("demo", "inspect", "report", "IN_REPO", "OUT_REPO", "HF_LEROBOT_HOME"):
        assert word in text, word
    for symbol in ("lambda_debias", "rho_0", "eta_0", "kappa", "Tukey", "cutoff c", "w_min", "bins B"):
        assert symbol in text, symbol


def test_json_prints_only_the_run_record(base_in, tmp_path, capsys):
    out = tmp_path / "out"
    assert run_cli([base_in, out, *FAST, "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record == curation_record(out)


def test_subcommands_are_dispatched(capsys):
    for command in ("demo", "inspect", "report"):
        assert run_cli([command, "--help"]) == 0
        assert f"pacer-curate {command}" in capsys.readouterr().out, command
    assert run_cli(["--version"]) == 0
    assert capsys.readouterr().out.startswith("pacer-curate ")


def test_inspect_flag_logs_the_curation_to_rerun(base_in, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert run_cli([base_in, tmp_path / "out", *FAST, "--inspect"]) == 0
    assert (tmp_path / "out.inspect.rrd").stat().st_size > 0  # headless: written next to the caller


def test_curating_a_curated_dataset_replaces_the_pacer_columns(base_out, tmp_path, capsys):
    out = tmp_path / "twice"
    assert run_cli([base_out, out, *FAST, "--seed", "1", "--phase-method", "learned"]) == 0
    assert "already has 'pacer.weight'" in capsys.readouterr().err
    table = data_table(out)
    assert table.column_names == data_table(base_out).column_names  # replaced in place, not duplicated
    assert not table.column("pacer.phase").equals(data_table(base_out).column("pacer.phase"))  # new seed


def test_run_record_has_phase_quality_for_every_episode(base_out):
    record = curation_record(base_out)
    quality = record["phase_quality"]
    episodes = {str(e["episode_index"]) for e in record["episodes"]}
    assert set(quality["kendall_tau"]) == episodes
    assert isinstance(quality["verdict"], str) and quality["verdict"]
