"""OUT's new features (pacer.phase, pacer.weight, pacer.action) follow the input's ``fps`` convention.

LeRobot's v2.1 -> v3.0 conversion writes the dataset's ``fps`` into every non-video feature of meta/info.json;
``LeRobotDataset.create`` writes none. The features dataset_io adds must look like the input's others.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from _cli_utils import VIDEO_KEY, write_v21_dataset

from pacer_curate import dataset_io as io
from pacer_curate.schema import PACER_COLUMNS, PHASE, RAW, TARGET, WEIGHT


def curated_features(src: io.SourceDataset, out: Path) -> dict[str, dict]:
    """Write ``src`` plus the three PACER columns and the kept raw action; OUT's info.json features."""
    n, action = src.num_frames, src.features["action"]
    scalar = {"dtype": "float32", "shape": [1], "names": None}
    target = {"dtype": "float32", "shape": list(action["shape"]), "names": action.get("names")}
    columns = {
        PHASE: io.NewFeature(np.linspace(0, 1, n), scalar),
        WEIGHT: io.NewFeature(np.ones(n), scalar),
        TARGET: io.NewFeature(src.vector("action"), target),
        RAW: io.NewFeature(src.vector("action"), dict(action)),
    }
    out.mkdir()
    io.write_curated(src, out, columns, link_videos=False)
    return json.loads((out / "meta" / "info.json").read_text())["features"]


def test_pacer_features_carry_the_input_fps_for_v21_inputs(tmp_path):
    src = io.read_dataset(write_v21_dataset(tmp_path / "v21", n_episodes=3, video=True))
    features = curated_features(src, tmp_path / "out")
    for name in (*PACER_COLUMNS, RAW, "action", "observation.state", "timestamp"):
        assert features[name]["fps"] == 30, name
    assert "fps" not in features[VIDEO_KEY]  # a video's rate is in its "info", as convert_info leaves it
    assert list(features[PHASE]) == ["dtype", "shape", "names", "fps"]  # convert_info appends it last


def test_pacer_features_carry_the_input_fps_for_converted_v30_inputs(bases, tmp_path):
    root = tmp_path / "v30"
    shutil.copytree(bases["v30"], root)
    info_path = root / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    for ft in info["features"].values():  # as LeRobot's convert_info leaves a v2.1 dataset
        if ft["dtype"] != "video":
            ft["fps"] = info["fps"]
    info_path.write_text(json.dumps(info, indent=4))
    features = curated_features(io.read_dataset(root), tmp_path / "out")
    assert all(features[name]["fps"] == info["fps"] for name in PACER_COLUMNS)


def test_pacer_features_carry_no_fps_when_the_input_features_carry_none(bases, tmp_path):
    src = io.read_dataset(bases["v30"])  # written by LeRobotDataset.create: no per-feature fps
    assert not any("fps" in ft for ft in src.features.values())
    features = curated_features(src, tmp_path / "out")
    assert not any("fps" in features[name] for name in (*PACER_COLUMNS, RAW))


def test_a_v21_input_with_a_fractional_fps_is_refused_naming_the_file_and_the_fix(tmp_path):
    root = write_v21_dataset(tmp_path / "v21", n_episodes=2)
    info_path = root / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["fps"] = 29.97
    info_path.write_text(json.dumps(info))
    before = info_path.read_bytes()
    with pytest.raises(io.DatasetError, match=r"info\.json.*fps is 29\.97, not a whole number.*nominal"):
        io.read_dataset(root)
    assert info_path.read_bytes() == before  # IN is never modified
    info["fps"] = 30.0  # a whole number written as a float is fine
    info_path.write_text(json.dumps(info))
    assert io.read_dataset(root).fps == 30.0
