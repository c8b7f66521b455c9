"""OUT always opens in stock LeRobot, whatever IN's videos: all, some or none of the files present."""

from __future__ import annotations

import shutil

import pytest
from _cli_utils import FAST, VIDEO_KEY, curation_record, make_dataset, run_cli

pytestmark = pytest.mark.slow  # encodes a few tiny h264 videos with LeRobot (~10 s)


@pytest.fixture(scope="module")
def with_videos(tmp_path_factory):
    """4 episodes, one camera, one video file per episode."""
    return make_dataset(
        tmp_path_factory.mktemp("videos") / "in", n_episodes=4, video=True, video_files_size_in_mb=1e-6
    )


def _videos(root):
    return sorted((root / "videos").rglob("*.mp4"))


def _without(src, tmp_path, drop: int):
    root = tmp_path / f"in_minus_{drop}"
    shutil.copytree(src, root)
    for path in _videos(root)[:drop]:
        path.unlink()
    return root


def _lerobot(root):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset("local/out", root=root)


def test_the_input_has_one_video_file_per_episode(with_videos):
    assert len(_videos(with_videos)) == 4


@pytest.mark.parametrize("missing", [0, 1, 4])
@pytest.mark.parametrize("mode", ["auto", "keep", "copy", "drop", "complete"])
def test_out_loads_offline_for_every_choice(with_videos, tmp_path, capsys, missing, mode):
    src = _without(with_videos, tmp_path, missing)
    out = tmp_path / "out"
    code = run_cli([src, out, *FAST, "--videos", mode])
    err = capsys.readouterr().err
    if mode in ("keep", "copy") and missing:
        assert code == 0 and "will not open it offline" in err  # what the user asked for, said plainly
        return
    if mode == "complete" and missing == 4:
        assert code == 1 and "--videos drop" in err and not out.exists()
        return
    assert code == 0, err
    ds = _lerobot(out)
    record = curation_record(out)
    chosen = record["videos"]["mode"]
    kept = 4 - missing if chosen == "complete" else 4
    assert ds.num_episodes == kept == record["summary"]["episodes"]
    assert ds.num_frames == record["summary"]["frames"]
    assert (VIDEO_KEY in ds.meta.video_keys) == (chosen != "drop")
    if mode == "auto" and missing:
        assert "videos:" in err and chosen in ("complete", "drop")
    if chosen in ("keep", "copy", "complete"):
        item = ds[0]  # decodes a frame of the camera
        assert item[VIDEO_KEY].shape[-2:] == (32, 32)


def test_copy_gives_files_that_do_not_share_the_inputs_inode(with_videos, tmp_path):
    out = tmp_path / "out"
    assert run_cli([with_videos, out, *FAST, "--videos", "copy"]) == 0
    for src, dst in zip(_videos(with_videos), _videos(out), strict=True):
        assert src.read_bytes() == dst.read_bytes() and src.stat().st_ino != dst.stat().st_ino
    assert curation_record(out)["videos"]["copied"] == 4
