"""A curation run (IN and OUT local folders, no dataset card, ``--phase-method time``) imports neither torch,
LeRobot, HF ``datasets`` nor ``sklearn.metrics``: start-up time and peak memory (``import lerobot.datasets``
loads torch and torchvision, seconds and ~700 MB). The hand-written copies that make this possible are pinned
to LeRobot's functions in test_dataset_io_lerobot_parity.py.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pyarrow.parquet as pq
from _cli_utils import make_dataset, write_v21_dataset

HEAVY = ("torch", "torchvision", "lerobot", "datasets", "sklearn.metrics", "huggingface_hub", "transformers")
V30_UNUSED = ("scipy.ndimage", "pyarrow.dataset")
"""Not imported by a small v3.0 curation either (~0.3 s and ~0.1 s of start-up): running medians of more than
``consensus._RANK_FILTER_ELEMENTS`` values use SciPy's rank filter, and ``pq.read_table`` would import
``pyarrow.dataset`` (pandas is imported anyway: pyarrow's array conversions load it)."""

SCRIPT = textwrap.dedent(
    """
    import json, sys
    from pacer_curate.cli import main

    runs, watched = json.loads(sys.argv[1]), json.loads(sys.argv[2])
    loaded = []
    for args in runs:
        try:
            main(args + ["--quiet", "--phase-method", "time"])
        except SystemExit as exit_:
            assert not exit_.code, (args, exit_.code)
        loaded.append(sorted(m for m in watched if m in sys.modules))  # after each run
    print(json.dumps(loaded))
    """
)


def test_a_curation_run_imports_no_torch_lerobot_datasets_or_sklearn(tmp_path):
    # v3.0 with a ground-truth column (detection metrics: AUROC), v2.1 (stats re-aggregated on reading) with
    # one video file missing (--videos auto keeps the complete episodes: stats re-aggregated again)
    v30 = make_dataset(tmp_path / "v30", n_episodes=3, corrupted=True)
    v21 = write_v21_dataset(tmp_path / "v21", n_episodes=4, video=True)
    sorted((v21 / "videos").rglob("*.mp4"))[0].unlink()
    runs = [[str(v30), str(tmp_path / "out30")], [str(v21), str(tmp_path / "out21")]]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1"}
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, json.dumps(runs), json.dumps(HEAVY + V30_UNUSED)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    after_v30, after_v21 = json.loads(proc.stdout.strip().splitlines()[-1])
    assert after_v30 == []
    assert [m for m in after_v21 if m in HEAVY] == []

    record = json.loads((tmp_path / "out30" / "meta" / "pacer" / "curation.json").read_text())
    assert 0.0 <= record["detection"]["auroc"] <= 1.0  # the AUROC was computed
    assert json.loads((tmp_path / "out21" / "meta" / "info.json").read_text())["total_episodes"] == 3
    schema = pq.read_schema(sorted((tmp_path / "out21" / "data").rglob("*.parquet"))[0])
    assert b"huggingface" in schema.metadata
