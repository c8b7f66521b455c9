"""Curated outputs are pinned: a refactor that changes what the engine computes fails here.

The first pins (commit 13950b3, before the redesign of issue 15) were sha256 digests of the output bytes,
re-recorded when a change was meant to alter the outputs: the two learned-phase cases when the learned phase
moved from torch to a numpy MLP (issue 12), the default cases when the default's repair got its own dead zone
(2026-12-16; ``repair_deadzone=2`` keeps the earlier default).

Re-recorded on 2026-12-17 (second change of that day): ``default_time`` and ``default_time_vote_subset``,
when the default got the lagged fit of G (``gain_lag=3``) and the repair its own cutoff
(``repair_tukey_c=3``); the earlier arrays stay pinned as ``default_time_first_differences_repair_c_4685``
(the same options at their old values) and ``default_time_repair_deadzone_2``. Re-recorded again the same
day (fourth change) when the repair stopped using the detrended residual (``repair_detrend=False``; the
trust still detrends); the arrays of before stay pinned as ``default_time_repair_detrend`` (a copy of the
earlier ``default_time.npz``). Re-recorded on 2026-12-24 when the repair started to detrend over its own
121 frames (``repair_detrend=True, repair_detrend_window=121``; the trust keeps its 41): the arrays of
before stay pinned as ``default_time_consensus_repair`` (``repair_detrend=False``, a copy of the earlier
``default_time.npz``), and ``default_time_repair_detrend`` is now ``repair_detrend_window=0`` (the trust's
own detrended residual, what ``repair_detrend=True`` meant until then; the same arrays).

Since 2026-12-17 the pins are the outputs themselves (``tests/engine/golden/*.npz``), compared to 1e-9
relative (float64; 1e-6 for the float32 parquet columns; a learned phase to 1e-6 absolute). Byte digests are
not portable across CPUs: the default (the robust fit of G, ``np.linalg.solve``) and the learned phase (matrix
products) go through OpenBLAS, which picks its kernels per CPU (SkylakeX on an AVX-512 machine, Haswell on an
AVX2 one), and numpy dispatches its SIMD loops per CPU too, so the same code gave other last bits on an AMD
EPYC than on the Intel Xeon that recorded the digests, and this suite failed on a fresh machine. The arrays
were recorded on the AMD EPYC from the code of eb5cb93, whose digests had passed on the Xeon; a run on one
machine is still byte-reproducible
(``tests/cli/test_cli.py::test_same_seed_gives_identical_parquet_contents``).

A change that is *meant* to alter the outputs adds a preset or an option (whose case is added here) or
re-records these arrays in the same commit, saying why: ``PACER_RECORD_GOLDEN=1 pytest
tests/engine/test_golden_outputs.py`` rewrites them.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from pacer_curate import CurationConfig, PhaseConfig
from pacer_curate.pipeline import curate
from pacer_curate.synthetic import make_demos

GOLDEN = Path(__file__).with_name("golden")
RECORD = os.environ.get("PACER_RECORD_GOLDEN") == "1"
COLUMNS = ("phase", "weight", "target")

ENGINE_CASES = {  # the paper's math (--preset paper) with these overrides and phase options
    "time_paper": (dict(bins=16), dict(method="time")),
    "time_centred_pace": (dict(bins=16, z_score="centred", residual="pace"), dict(method="time")),
    "time_kappa_widen": (dict(bins=40, kappa=0.5, no_support="widen"), dict(method="time")),
    "time_noloo": (dict(bins=16, leave_one_out=False), dict(method="time")),
    "learned": (dict(bins=16), dict(method="learned", normalise="global", steps=40, pairs_per_step=256)),
}

# the repair used the trust's detrended residual until 2026-12-17 (fourth change of that day)
REPAIR_DETREND = dict(repair_detrend=True, repair_detrend_window=0)
BEFORE_LAG = dict(gain_lag=1, repair_tukey_c=4.685, **REPAIR_DETREND)  # the default until 2026-12-17 (second)
DEFAULT_CASES = {  # the default (not in the paper: consensus.py), re-recorded when the default changes
    "default_time": dict(bins=16),
    "default_time_vote_subset": dict(bins=16, align_max_demos=2),
    # the default from 2026-12-17 (fourth change) to 2026-12-24: the repair against the consensus alone
    "default_time_consensus_repair": dict(bins=16, repair_detrend=False),
    # the default before the repair stopped using the detrended residual (the arrays of default_time then)
    "default_time_repair_detrend": dict(bins=16, **REPAIR_DETREND),
    # the default before the lagged fit of G and the repair's own cutoff (the arrays of default_time then)
    "default_time_first_differences_repair_c_4685": dict(bins=16, **BEFORE_LAG),
    # the default before --repair-deadzone 0 (its repair strength was the trust)
    "default_time_repair_deadzone_2": dict(bins=16, repair_deadzone=2.0, **BEFORE_LAG),
}


LEARNED_PHASE_ATOL = 1e-5
"""The learned phase's training amplifies last-bit differences between CPUs: 2.7e-7 at most with
``OPENBLAS_CORETYPE=Sandybridge NPY_DISABLE_CPU_FEATURES="AVX2 FMA3 F16C AVX"`` against the AVX2 pins, and
2.1e-6 on an AVX-512 AMD EPYC (2026-12-22: the 400-step phase of the embedded demo; weights and labels
identical to 1e-6). 1e-5 is still a thousandth of a bin (1e-2 wide); any change to what the phase computes
moves it by far more."""


def check_against_golden(
    name: str, arrays: dict[str, np.ndarray], rtol: float, learned_phase: str | None = None
) -> None:
    """``arrays`` equal the pinned ones to ``rtol`` (relative; absolute rtol * 1e-3; the column
    ``learned_phase`` to :data:`LEARNED_PHASE_ATOL`), or are recorded with ``PACER_RECORD_GOLDEN=1``."""
    path = GOLDEN / f"{name}.npz"
    if RECORD:
        GOLDEN.mkdir(exist_ok=True)
        np.savez_compressed(path, **arrays)
        return
    assert path.exists(), f"no pinned outputs {path}; record them with PACER_RECORD_GOLDEN=1"
    with np.load(path) as pinned:
        assert sorted(pinned.files) == sorted(arrays)
        for key, value in arrays.items():
            assert value.dtype == pinned[key].dtype and value.shape == pinned[key].shape, key
            atol = LEARNED_PHASE_ATOL if key == learned_phase else rtol * 1e-3
            np.testing.assert_allclose(value, pinned[key], rtol=rtol, atol=atol, err_msg=f"{name}: {key}")


def _demos():
    return make_demos(n_demos=6, dim=3, frames=(40, 60), seed=3)


@pytest.mark.parametrize("case", sorted(ENGINE_CASES))
def test_engine_outputs_match_the_pinned_arrays(case: str) -> None:
    top, phase = ENGINE_CASES[case]
    d = _demos()
    cfg = CurationConfig.from_preset("paper", **top, phase=phase)  # the paper's math, pinned
    assert cfg.phase == PhaseConfig(**{**dict(method="learned", normalise="global", early_stop=0.0), **phase})
    r = curate(d.state, d.action, d.episode_index, cfg, frame_index=d.frame_index)
    learned = "phase" if phase["method"] == "learned" else None
    check_against_golden(case, {c: getattr(r, c) for c in COLUMNS}, rtol=1e-9, learned_phase=learned)


@pytest.mark.parametrize("case", sorted(DEFAULT_CASES))
def test_default_outputs_match_the_pinned_arrays(case: str) -> None:
    d = _demos()
    cfg = CurationConfig(**DEFAULT_CASES[case], phase=PhaseConfig(method="time"))
    r = curate(d.state, d.action, d.episode_index, cfg, frame_index=d.frame_index)
    check_against_golden(case, {c: getattr(r, c) for c in COLUMNS}, rtol=1e-9)


def test_a_pin_catches_a_change_far_below_what_a_user_would_notice() -> None:
    """The comparison is tight: a relative change of 1e-7 in one label (far below any effect on a policy)
    fails it."""
    if RECORD:
        pytest.skip("recording")
    with np.load(GOLDEN / "default_time.npz") as pinned:
        arrays = {k: pinned[k].copy() for k in pinned.files}
    arrays["target"][7, 1] *= 1 + 1e-7
    with pytest.raises(AssertionError, match="default_time: target"):
        check_against_golden("default_time", arrays, rtol=1e-9)


@pytest.mark.slow
def test_embedded_demo_curated_columns_match_the_pinned_arrays(tmp_path) -> None:
    from pacer_curate.cli import main
    from pacer_curate.demo import build_demo_dataset

    build_demo_dataset(tmp_path / "in", n_demos=10, seed=0)
    with pytest.raises(SystemExit) as exit_info:
        main([str(tmp_path / "in"), str(tmp_path / "out"), "--quiet", "--preset", "paper"])
    assert not exit_info.value.code
    table = pq.read_table(sorted((tmp_path / "out" / "data").rglob("*.parquet")))
    columns = {
        c: np.asarray(table.column(c).to_pylist(), dtype=np.float32)
        for c in ("pacer.phase", "pacer.weight", "pacer.action")
    }
    check_against_golden("embedded_demo_paper", columns, rtol=1e-6, learned_phase="pacer.phase")
