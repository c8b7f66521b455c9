"""The Rerun recording of `pacer-curate inspect`, read back with Rerun's own reader."""

from __future__ import annotations

import numpy as np
import pytest
from _viz_utils import drop_columns, read_rrd, unpack_rgba, write_curated_fixture
from typer.testing import CliRunner

from pacer_curate.viz import paths as P
from pacer_curate.viz.data import flatten_names, load_curated
from pacer_curate.viz.inspect import app, log_curation
from pacer_curate.viz.summary import spatial_dims


@pytest.fixture(scope="module")
def curated(tmp_path_factory: pytest.TempPathFactory):
    return write_curated_fixture(tmp_path_factory.mktemp("viz") / "curated")


@pytest.fixture(scope="module")
def recording(curated, tmp_path_factory: pytest.TempPathFactory):
    out = log_curation(curated.root, save=tmp_path_factory.mktemp("rrd") / "inspect.rrd")
    return read_rrd(out)


def _episode(frames, ep):
    return frames[frames["episode_index"] == ep]


def test_rrd_has_one_sample_per_frame_for_every_documented_episode_entity(curated, recording):
    entities, blueprints = recording
    assert blueprints == 1
    for ep, length in enumerate(curated.lengths):
        for dim in ("vx", "vy"):
            for kind in ("raw", "repaired"):
                data = entities[P.episode_action(ep, dim, kind)]
                assert data.rows == length
                assert set(data.times) == {"frame_index", "timestamp", "phase"}
        for dim in ("x", "y"):
            assert entities[P.episode_state(ep, dim)].rows == length
        weight = entities[P.episode_weight(ep, "value")]
        expected = _episode(curated.frames, ep)["pacer.weight"].to_numpy()
        np.testing.assert_allclose(np.concatenate(weight.values), expected, rtol=1e-6)
        assert weight.times["frame_index"] == list(range(length))
        assert entities[P.space_position(ep)].rows == length


def test_rrd_action_values_and_phase_time_line_match_the_dataset(curated, recording):
    entities, _ = recording
    ep = 1
    frames = _episode(curated.frames, ep)
    raw = entities[P.episode_action(ep, "vy", "raw")]
    repaired = entities[P.episode_action(ep, "vy", "repaired")]
    np.testing.assert_allclose(np.concatenate(raw.values), np.stack(frames["action"])[:, 1], rtol=1e-6)
    np.testing.assert_allclose(
        np.concatenate(repaired.values), np.stack(frames["pacer.action"])[:, 1], rtol=1e-6
    )
    ticks = np.round(frames["pacer.phase"].to_numpy(np.float64) * P.PHASE_TICKS)
    np.testing.assert_array_equal(raw.times["phase"], ticks)


def test_ribbon_entities_have_one_sample_per_non_empty_bin(curated, recording):
    entities, _ = recording
    ribbon = load_curated(curated.root).ribbon
    filled = int((ribbon["count"] > 0).sum())
    assert 0 < filled < curated.bins  # the fixture leaves a bin empty
    for kind in ("median", "upper", "lower"):
        assert entities[P.ribbon_action(-1, "vx", kind)].rows == filled
    assert entities[P.ribbon_magnitude(-1, "beta_a")].rows == filled
    median = np.concatenate(entities[P.ribbon_action(-1, "vx", "median")].values)
    upper = np.concatenate(entities[P.ribbon_action(-1, "vx", "upper")].values)
    mad = ribbon.loc[ribbon["count"] > 0, "mad"].to_numpy()
    np.testing.assert_allclose(upper - median, mad, rtol=1e-6)


def test_summary_entities_and_ribbon_path_are_logged(curated, recording):
    entities, _ = recording
    for path in (P.SUMMARY_MEAN_WEIGHT, P.SUMMARY_FRACTION_DOWN, P.SUMMARY_TEXT, P.space_ribbon(-1)):
        assert path in entities
    bars = entities[P.SUMMARY_MEAN_WEIGHT].static["BarChart:values"][0][0]
    expected = curated.frames.groupby("episode_index")["pacer.weight"].mean().to_numpy()
    np.testing.assert_allclose(bars["buffer"], expected, rtol=1e-6)
    fraction = entities[P.SUMMARY_FRACTION_DOWN].static["BarChart:values"][0][0]["buffer"]
    expected = (curated.frames["pacer.weight"] < 0.5).groupby(curated.frames["episode_index"]).mean()
    np.testing.assert_allclose(fraction, expected.to_numpy())
    text = entities[P.SUMMARY_TEXT].static["TextDocument:text"][0][0]
    assert "| 0 |" in text and "Worst segments" in text


@pytest.mark.parametrize("threshold", [0.5, 0.95])
def test_downweighted_points_are_exactly_the_frames_below_threshold(curated, tmp_path, threshold):
    entities, _ = read_rrd(log_curation(curated.root, save=tmp_path / "t.rrd", threshold=threshold))
    for ep in range(len(curated.lengths)):
        frames = _episode(curated.frames, ep)
        low = frames.loc[frames["pacer.weight"] < threshold, "frame_index"].tolist()
        for path in (P.episode_weight(ep, "downweighted"), P.episode_action(ep, "vx", "downweighted")):
            if low:
                assert entities[path].times["frame_index"] == low
            else:
                assert path not in entities
        path = entities[P.space_path(ep)].static
        colours = [unpack_rgba(c) for c in path["LineStrips2D:colors"][0]]
        red = [k for k, c in enumerate(colours) if c == P.DOWN]
        assert red == [k for k in low if k < len(frames) - 1]  # segment k starts at frame k


def test_ground_truth_corruption_is_marked_at_its_frames(curated, recording):
    entities, _ = recording
    for ep in range(len(curated.lengths)):
        frames = _episode(curated.frames, ep)
        bad = frames.loc[frames["ground_truth.corrupted"] > 0.5, "frame_index"].tolist()
        path = P.episode_weight(ep, "ground_truth")
        if bad:
            assert entities[path].times["frame_index"] == bad
        else:
            assert path not in entities


def test_fixture_has_both_downweighted_and_borderline_frames(curated):
    w = curated.frames["pacer.weight"]
    assert (w < 0.5).sum() > 0 and (w == 0.5).sum() > 0  # the strict comparison above is exercised


def test_dataset_without_spatial_state_logs_no_path(tmp_path):
    fx = write_curated_fixture(tmp_path / "joints", spatial=False, lengths=(30, 35))
    entities, blueprints = read_rrd(log_curation(fx.root, save=tmp_path / "j.rrd"))
    assert not [e for e in entities if e.startswith("space/")]
    assert entities[P.episode_weight(1, "value")].rows == 35
    assert entities[P.episode_state(0, "joint_4")].rows == 30
    assert blueprints == 1


def test_episode_option_logs_only_the_chosen_episodes(curated, tmp_path):
    entities, _ = read_rrd(log_curation(curated.root, episodes=[2], save=tmp_path / "e.rrd"))
    logged = {e.split("/")[1] for e in entities if e.startswith("episodes/")}
    assert logged == {"2"}


def test_cli_headless_writes_rrd_to_the_working_directory(curated, tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(app, [str(curated.root), "--episode", "0", "--episode", "1"])
    assert result.exit_code == 0, result.output
    written = tmp_path / "curated.inspect.rrd"
    assert written.is_file() and f"rerun {written}" in result.output
    entities, _ = read_rrd(written)
    assert {e.split("/")[1] for e in entities if e.startswith("episodes/")} == {"0", "1"}


def test_cli_save_option_writes_that_file(curated, tmp_path):
    out = tmp_path / "sub" / "mine.rrd"
    result = CliRunner().invoke(app, [str(curated.root), "--save", str(out)])
    assert result.exit_code == 0, result.output
    assert out.is_file()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--episode", "7"], "episode(s) [7] not in"),
        (["--save", "x.txt"], "must end in .rrd"),
        (["--threshold", "2"], "threshold must be in [0, 1]"),
    ],
)
def test_cli_bad_input_is_a_one_line_error(curated, tmp_path, args, message):
    result = CliRunner().invoke(app, [str(curated.root), *args])
    assert result.exit_code == 2
    assert message in result.output


def test_uncurated_dataset_is_a_clear_error(tmp_path):
    fx = write_curated_fixture(tmp_path / "plain")
    drop_columns(fx.root, ("pacer.phase", "pacer.weight", "pacer.action"))  # as LeRobot wrote it: IN
    with pytest.raises(ValueError, match="run `pacer-curate IN OUT` first"):
        load_curated(fx.root)
    with pytest.raises(ValueError, match="not a LeRobot dataset"):
        load_curated(tmp_path / "nowhere")


@pytest.mark.parametrize(
    ("text", "message"), [("{not json", "is not valid JSON"), ("[1, 2]", "holds a list")]
)
def test_a_corrupt_run_record_is_refused_in_one_line_naming_the_file(tmp_path, text, message):
    """The viewer reads meta/pacer/curation.json through CurationReport.read, the project's one reader."""
    fx = write_curated_fixture(tmp_path / "out")
    (fx.root / "meta" / "pacer" / "curation.json").write_text(text)
    with pytest.raises(ValueError, match=message) as info:
        load_curated(fx.root)
    assert "curation.json" in str(info.value) and "re-run pacer-curate" in str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("names", "dim", "expected"),
    [
        (["x", "y"], 2, ["x", "y"]),
        ({"motors": ["a b", "c/d"]}, 2, ["a_b", "c_d"]),
        ([["j", "j"]], 2, ["j", "j_1"]),
        (None, 3, ["0", "1", "2"]),
        (["x"], 2, ["0", "1"]),
    ],
)
def test_names_are_flattened_and_made_entity_safe(names, dim, expected):
    assert flatten_names(names, dim) == expected


@pytest.mark.parametrize(
    ("names", "expected"),
    [
        (["x", "y"], [0, 1]),
        (["grip", "ee_pos.z", "ee_pos.x", "ee_pos.y"], [2, 3, 1]),
        (["ee_pos_0", "ee_pos_1", "ee_pos_2", "gripper"], [0, 1, 2]),
        (["0", "1"], [0, 1]),
        (["0", "1", "2", "3"], None),
        (["vx", "vy"], None),
        ([f"joint_{i}" for i in range(3)], None),
    ],
)
def test_spatial_dims_from_names_or_shape(names, expected):
    assert spatial_dims(names, len(names)) == expected


def test_viewer_that_cannot_start_falls_back_to_a_file(curated, tmp_path, monkeypatch):
    import rerun as rr

    def broken_spawn(self, **kwargs):
        raise RuntimeError("no rerun binary")

    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(rr.RecordingStream, "spawn", broken_spawn)
    monkeypatch.chdir(tmp_path)
    written = log_curation(curated.root, episodes=[1], spawn=True)
    assert written == tmp_path / "curated.inspect.rrd"
    entities, _ = read_rrd(written)
    assert entities[P.episode_weight(1, "value")].rows == curated.lengths[1]


def test_three_d_position_is_logged_as_a_3d_path(tmp_path):
    import rerun as rr

    from pacer_curate.viz.bench import synthetic_curation
    from pacer_curate.viz.inspect import log_dataset

    ds = synthetic_curation(episodes=2, frames=20, d_a=3, bins=8)
    out = tmp_path / "3d.rrd"
    rec = rr.RecordingStream("pacer_curate_test", recording_id="3d")
    rec.save(out)
    log_dataset(rec, ds, 0.5)
    rec.flush()
    rec.disconnect()
    entities, _ = read_rrd(out)
    strips = entities[P.space_path(0)].static["LineStrips3D:strips"][0]
    assert len(strips) == 19 and all(len(point) == 3 for seg in strips for point in seg)
    assert entities[P.space_position(1)].rows == 20
    assert "LineStrips3D:strips" in entities[P.space_ribbon(-1)].static
