"""Curated outputs are pinned bit for bit: a refactor that changes what the engine computes fails here.

The hashes were recorded before the redesign (issue 15) with the code of commit 13950b3. A change that is
*meant* to alter the outputs (a new default, a new statistic) must add a new preset or update these hashes
in the same commit, saying why.

Re-recorded since: the two learned-phase hashes (``learned`` and the embedded demo), when the learned phase
moved from torch to a numpy MLP (issue 12: a curation process imports no torch; other floats, the same
loss, optimiser and seed handling). Every time-phase and default hash is unchanged.

Re-recorded on 2026-12-16: the two default hashes, when the default's repair got its own dead zone
(``repair_deadzone=0``, docs/results/regimes.md); ``repair_deadzone=2`` reproduces the old hash.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pyarrow.parquet as pq
import pytest

from pacer_curate import CurationConfig, PhaseConfig
from pacer_curate.pipeline import curate
from pacer_curate.synthetic import make_demos

ENGINE_CASES = {
    "time_paper": (dict(bins=16), dict(method="time"), "2600ebc5758fe3aa"),
    "time_centred_pace": (
        dict(bins=16, z_score="centred", residual="pace"),
        dict(method="time"),
        "a893521a6038ba9a",
    ),
    "time_kappa_widen": (
        dict(bins=40, kappa=0.5, no_support="widen"),
        dict(method="time"),
        "68b4711536d4c2ce",
    ),
    "time_noloo": (dict(bins=16, leave_one_out=False), dict(method="time"), "42b423cb3508642a"),
    "learned": (
        dict(bins=16),
        dict(method="learned", normalise="global", steps=40, pairs_per_step=256),
        "9aa63cca17c6f211",
    ),
}


DEFAULT_CASES = {  # the default (not in the paper: consensus.py), pinned when it became the default
    "default_time": (dict(bins=16), "ab08ad130a868719"),
    "default_time_vote_subset": (dict(bins=16, align_max_demos=2), "0d9c9b3a8d32b0b7"),
    # the default before --repair-deadzone 0 (its repair strength was the trust): the hashes of that time
    "default_time_repair_deadzone_2": (dict(bins=16, repair_deadzone=2.0), "ec5597f7b8ae073c"),
}


def digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("case", sorted(ENGINE_CASES))
def test_engine_outputs_match_the_pinned_hash(case: str) -> None:
    top, phase, expected = ENGINE_CASES[case]
    d = make_demos(n_demos=6, dim=3, frames=(40, 60), seed=3)
    cfg = CurationConfig.from_preset("paper", **top, phase=phase)  # the paper's math, pinned
    assert cfg.phase == PhaseConfig(**{**dict(method="learned", normalise="global", early_stop=0.0), **phase})
    r = curate(d.state, d.action, d.episode_index, cfg, frame_index=d.frame_index)
    assert digest(r.phase, r.weight, r.target) == expected


@pytest.mark.parametrize("case", sorted(DEFAULT_CASES))
def test_default_outputs_match_the_pinned_hash(case: str) -> None:
    top, expected = DEFAULT_CASES[case]
    d = make_demos(n_demos=6, dim=3, frames=(40, 60), seed=3)
    cfg = CurationConfig(**top, phase=PhaseConfig(method="time"))
    r = curate(d.state, d.action, d.episode_index, cfg, frame_index=d.frame_index)
    assert digest(r.phase, r.weight, r.target) == expected


@pytest.mark.slow
def test_embedded_demo_curated_columns_match_the_pinned_hash(tmp_path) -> None:
    from pacer_curate.cli import main
    from pacer_curate.demo import build_demo_dataset

    build_demo_dataset(tmp_path / "in", n_demos=10, seed=0)
    with pytest.raises(SystemExit) as exit_info:
        main([str(tmp_path / "in"), str(tmp_path / "out"), "--quiet", "--preset", "paper"])
    assert not exit_info.value.code
    table = pq.read_table(sorted((tmp_path / "out" / "data").rglob("*.parquet")))
    columns = [
        np.asarray(table.column(c).to_pylist(), dtype=np.float32)
        for c in ("pacer.phase", "pacer.weight", "pacer.action")
    ]
    assert digest(*columns) == "2c263d1914d12447"
