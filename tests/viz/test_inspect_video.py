"""`pacer-curate inspect` with the camera: each episode's frames beside its trust (Rerun AssetVideo +
VideoFrameReference), read back from the .rrd and compared with the frame times PyAV decodes from the file."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from _viz_utils import VIDEO_FILE, read_rrd, write_curated_fixture, write_test_video
from typer.testing import CliRunner

from pacer_curate.viz import paths as P
from pacer_curate.viz.data import load_curated
from pacer_curate.viz.inspect import app, build_blueprint, log_curation

CAMERA = "observation.images.front"


def decoded_pts_nanos(path) -> np.ndarray:
    """Presentation time of every frame of an .mp4, in ns, as PyAV decodes it (independent of Rerun)."""
    import av

    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        pts = [int(round(frame.pts * stream.time_base * 10**9)) for frame in container.decode(stream)]
    return np.sort(np.array(pts, dtype=np.int64))


def episode_starts(root, key: str) -> dict[int, float]:
    """meta/episodes' videos/<key>/from_timestamp per episode."""
    table = pq.read_table(next((root / "meta" / "episodes").glob("*/*.parquet"))).to_pydict()
    return dict(zip(table["episode_index"], table[f"videos/{key}/from_timestamp"], strict=True))


def assert_one_frame_reference_per_frame(entities, root, frames, key: str, fps: float) -> None:
    """Every episode: one reference per frame, on the three time lines, pointing at the file's asset, at the
    decoded frame nearest to from_timestamp + timestamp (within half a frame of it)."""
    rel = VIDEO_FILE.format(key=key)
    asset = P.video_asset(rel)
    assert entities[asset].static["AssetVideo:blob"][0][0] == list((root / rel).read_bytes())
    assert entities[asset].static["AssetVideo:media_type"] == [["video/mp4"]]
    pts = decoded_pts_nanos(root / rel)
    starts = episode_starts(root, key)
    for ep, group in frames.groupby("episode_index"):
        camera = entities[P.episode_camera(int(ep), key)]
        assert camera.rows == len(group)
        assert set(camera.times) == {"frame_index", "timestamp", "phase"}
        assert camera.times["frame_index"] == group["frame_index"].tolist()
        assert camera.components["VideoFrameReference:video_reference"] == [[asset]] * len(group)
        logged = np.concatenate(camera.components["VideoFrameReference:timestamp"]).astype(np.int64)
        wanted = (starts[int(ep)] + group["timestamp"].to_numpy(np.float64)) * 1e9
        nearest = pts[np.abs(pts[None, :] - wanted[:, None]).argmin(axis=1)]
        np.testing.assert_array_equal(logged, nearest)
        assert np.abs(logged - wanted).max() < 0.5e9 / fps
        assert len(set(logged.tolist())) == len(group)  # one distinct video frame per dataset frame


def _views(item) -> list:
    """The views under a blueprint container (views have an origin; containers hold views or containers)."""
    if hasattr(item, "origin"):
        return [item]
    return [view for child in item.contents for view in _views(child)]


@pytest.fixture(scope="module")
def with_camera(tmp_path_factory: pytest.TempPathFactory):
    return write_curated_fixture(tmp_path_factory.mktemp("camera") / "curated", camera=CAMERA)


def test_camera_frames_are_referenced_one_per_frame_at_the_episode_times(with_camera, tmp_path):
    entities, _ = read_rrd(log_curation(with_camera.root, save=tmp_path / "cam.rrd"))
    assert_one_frame_reference_per_frame(entities, with_camera.root, with_camera.frames, CAMERA, fps=10)
    assert [e for e in entities if e.startswith("videos/")] == [P.video_asset(VIDEO_FILE.format(key=CAMERA))]


def test_camera_view_sits_next_to_the_trust_plot_of_each_episode_tab(with_camera):
    ds = load_curated(with_camera.root)
    tabs = build_blueprint(ds, 0.5).root_container.contents[1:]  # after the overview
    assert tabs
    for tab in tabs:
        episode = int(tab.name.split()[-1])
        top = tab.contents[0]  # the row above the action plots
        kinds = [(type(view).__name__, view.origin) for view in top.contents]
        assert kinds == [
            ("Spatial2DView", P.episode_camera(episode, CAMERA)),
            ("TimeSeriesView", f"episodes/{episode}/weight"),
        ]
    assert len([v for v in _views(build_blueprint(ds, 0.5).root_container) if "/camera/" in v.origin]) == 3
    without = build_blueprint(dataclasses.replace(ds, videos={}), 0.5)
    assert not [v for v in _views(without.root_container) if "/camera/" in v.origin]


def test_only_the_chosen_episodes_frames_are_logged(with_camera, tmp_path):
    entities, _ = read_rrd(log_curation(with_camera.root, episodes=[1], save=tmp_path / "one.rrd"))
    cameras = [e for e in entities if "/camera/" in e]
    assert cameras == [P.episode_camera(1, CAMERA)]


def test_no_video_option_leaves_the_camera_out(with_camera, tmp_path):
    result = CliRunner().invoke(
        app, [str(with_camera.root), "--no-video", "--save", str(tmp_path / "nv.rrd")]
    )
    assert result.exit_code == 0, result.output
    entities, _ = read_rrd(tmp_path / "nv.rrd")
    assert not [e for e in entities if "/camera/" in e or e.startswith("videos/")]
    assert entities[P.episode_weight(0, "value")].rows == with_camera.lengths[0]


def test_missing_videos_still_inspect_with_a_one_line_note(tmp_path, capsys):
    fx = write_curated_fixture(tmp_path / "novideo", camera=CAMERA, video_files=False)
    info = json.loads((fx.root / "meta" / "info.json").read_text())
    assert info["features"][CAMERA]["dtype"] == "video"  # declared, but the file is not there
    entities, blueprints = read_rrd(log_curation(fx.root, save=tmp_path / "nv.rrd"))
    assert blueprints == 1
    assert not [e for e in entities if "/camera/" in e or e.startswith("videos/")]
    for ep, length in enumerate(fx.lengths):
        assert entities[P.episode_weight(ep, "value")].rows == length
    notes = [line for line in capsys.readouterr().err.splitlines() if line.startswith("note:")]
    expected = f"note: camera {CAMERA}: {VIDEO_FILE.format(key=CAMERA)} missing; camera not shown"
    assert notes == [expected]


def test_frames_past_the_end_of_the_video_show_its_last_frame_with_a_note(tmp_path, capsys):
    fx = write_curated_fixture(tmp_path / "short", camera=CAMERA, video_files=False)
    write_test_video(fx.root / VIDEO_FILE.format(key=CAMERA), 50, fps=10)  # episode 0 (40) and 10 more
    entities, _ = read_rrd(log_curation(fx.root, save=tmp_path / "short.rrd"))
    last = int(decoded_pts_nanos(fx.root / VIDEO_FILE.format(key=CAMERA))[-1])
    second = np.concatenate(entities[P.episode_camera(1, CAMERA)].components["VideoFrameReference:timestamp"])
    assert second[:10].tolist() == [4_000_000_000 + k * 100_000_000 for k in range(10)]
    assert set(second[10:].tolist()) == {last}
    notes = [line for line in capsys.readouterr().err.splitlines() if line.startswith("note:")]
    tail = "fall outside file-000.mp4; they show its nearest frame"
    assert notes == [
        f"note: camera {CAMERA}: 45 frame(s) of episode 1 {tail}",
        f"note: camera {CAMERA}: 48 frame(s) of episode 2 {tail}",
    ]


@pytest.mark.slow  # builds a LeRobot dataset with an h264 video and curates it (~15-50 s on 2 cores)
def test_a_dataset_written_by_lerobot_shows_its_camera(tmp_path):
    from _cli_utils import FAST, VIDEO_KEY, data_table, make_dataset, run_cli

    raw = make_dataset(tmp_path / "raw", video=True)
    assert run_cli([raw, tmp_path / "out", *FAST]) == 0
    out = tmp_path / "out"
    frames = data_table(out).select(["episode_index", "frame_index", "timestamp"]).to_pandas()
    frames = frames.sort_values(["episode_index", "frame_index"])
    assert run_cli(["inspect", out, "--save", tmp_path / "real.rrd"]) == 0
    entities, _ = read_rrd(tmp_path / "real.rrd")
    fps = json.loads((out / "meta" / "info.json").read_text())["fps"]
    assert_one_frame_reference_per_frame(entities, out, frames, VIDEO_KEY, fps=fps)
