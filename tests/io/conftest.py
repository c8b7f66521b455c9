"""Base datasets for the input-integrity tests, built once per session (both layouts)."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
from _cli_utils import make_dataset, write_v21_dataset

logging.getLogger("lerobot.utils.import_utils").setLevel(logging.ERROR)  # the torchcodec notice is noise


@pytest.fixture(scope="session")
def bases(tmp_path_factory) -> dict[str, Path]:
    """``v30``: 4 episodes in one data file; ``v30multi``: 2 tasks x 3 episodes, one data file per episode;
    ``v21``: 4 episodes written by hand in the v2.1 layout. Never modified: cases copy them."""
    root = tmp_path_factory.mktemp("integrity-bases")
    return {
        "v30": make_dataset(root / "v30", n_episodes=4),
        "v30multi": make_dataset(root / "v30multi", n_episodes=3, tasks=2, data_files_size_in_mb=0.001),
        "v21": write_v21_dataset(root / "v21", n_episodes=4),
    }
