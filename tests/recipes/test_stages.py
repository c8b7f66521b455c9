"""Recipe stages are reused only while the inputs they were made from hold (recipes/stages.py)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from recipes.stages import Stage, dataset_digest, portable


def _made(path: Path, inputs: dict) -> Stage:
    path.mkdir(parents=True)
    (path / "model.bin").write_bytes(b"weights")
    stage = Stage(path, inputs)
    stage.done()
    return stage


def test_a_stage_is_reused_while_its_inputs_hold_and_redone_when_one_changes(tmp_path) -> None:
    inputs = {"data": "abc", "command": ["--steps", "10"], "versions": {"torch": "2"}}
    _made(tmp_path / "run", inputs)
    said: list[str] = []
    assert Stage(tmp_path / "run", dict(inputs)).reusable(said.append)
    assert said == [] and (tmp_path / "run" / "model.bin").exists()

    changed = {**inputs, "data": "abd"}
    assert not Stage(tmp_path / "run", changed).reusable(said.append)
    assert not (tmp_path / "run").exists() and not (tmp_path / "run.stage.json").exists()
    assert said == [f"{tmp_path / 'run'}: stale (data changed): redoing it"]


def test_tuples_and_key_order_do_not_make_a_stage_stale(tmp_path) -> None:
    _made(tmp_path / "run", {"command": ("--a", "1"), "b": 2})
    assert Stage(tmp_path / "run", {"b": 2, "command": ["--a", "1"]}).reusable()


def test_a_result_without_a_record_is_redone(tmp_path) -> None:
    """A result from before the records, or one whose stage was cut short before recording, is not trusted."""
    (tmp_path / "seed0.json").write_text("{}")
    said: list[str] = []
    assert not Stage(tmp_path / "seed0.json", {"model": "x"}).reusable(said.append)
    assert not (tmp_path / "seed0.json").exists()
    assert "no stage record" in said[0]


def test_a_record_without_its_result_is_not_reused(tmp_path) -> None:
    stage = _made(tmp_path / "run", {"a": 1})
    (tmp_path / "run" / "model.bin").unlink()
    (tmp_path / "run").rmdir()
    assert not stage.reusable() and not stage.record.exists()


def test_dataset_digest_follows_the_data_and_not_the_run_record(tmp_path) -> None:
    root = tmp_path / "ds"
    (root / "data" / "chunk-000").mkdir(parents=True)
    (root / "meta" / "pacer").mkdir(parents=True)
    (root / "data" / "chunk-000" / "file-000.parquet").write_bytes(b"frames")
    (root / "meta" / "pacer" / "curation.json").write_text('{"created_utc": "then"}')
    (root / "README.md").write_text("card")
    before = dataset_digest(root)
    (root / "meta" / "pacer" / "curation.json").write_text('{"created_utc": "now"}')
    (root / "README.md").write_text("another card")
    assert dataset_digest(root) == before  # the record's time and timings are not data
    (root / "data" / "chunk-000" / "file-000.parquet").write_bytes(b"frameS")
    assert dataset_digest(root) != before


def test_commands_are_recorded_without_the_work_folders_path(tmp_path) -> None:
    work = tmp_path / "w"
    assert portable([f"--output_dir={work}/train/bc", "--steps=3"], work=work) == [
        "--output_dir=WORK/train/bc",
        "--steps=3",
    ]


def test_franka_curations_are_redone_exactly_when_their_options_or_raw_demos_change(tmp_path, monkeypatch):
    """The recipe-level chain: same inputs reuse the curation, new options or new demos redo it."""
    pytest.importorskip("lerobot_env_pacer_wipe")
    from recipes.franka_wipe import experiment
    from recipes.franka_wipe.demos import DemoConfig

    said: list[str] = []
    cfg = experiment.RunConfig(out=tmp_path / "out", demos=DemoConfig(n_demos=3, perturb_rate=1.0))
    cfg.say = said.append  # type: ignore[method-assign]
    experiment.prepare_data(cfg, {"time"})
    assert [m for m in said if m.startswith(("generating", "curating"))] == [
        f"generating 3 open-arc demonstrations -> {cfg.out / 'data' / 'raw'}",
        f"curating (time) -> {cfg.out / 'data' / 'curated_time'}",
    ]
    said.clear()
    experiment.prepare_data(cfg, {"time"})
    assert said == []  # nothing changed: both stages reused

    monkeypatch.setitem(experiment.CURATIONS, "time", (*experiment.CURATIONS["time"], "--tukey-c", "4"))
    experiment.prepare_data(cfg, {"time"})
    assert said[0].endswith("curated_time: stale (options changed): redoing it")
    assert said[1].startswith("curating (time)") and len(said) == 2  # the raw demos were kept

    said.clear()
    cfg.demos = dataclasses.replace(cfg.demos, seed=1)
    experiment.prepare_data(cfg, {"time"})
    assert "raw: stale (demos changed)" in said[0] and said[1].startswith("generating")
    assert "curated_time: stale (raw changed)" in said[2] and said[3].startswith("curating (time)")
