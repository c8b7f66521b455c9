"""The acceptance checks that need no training: calibration on clean data, detection, real-like recordings.

* clean synthetic data (no slips) in 2, 7, 14 and 26 dimensions: the fraction of frames with w >= 0.9,
  on the project's generator (:func:`pacer_curate.synthetic.make_demos` with no segments) and on this
  recipe's simulator;
* detection AUROC of 1 - w against the planted segments on the project's 20- and 200-demo sets
  (:func:`pacer_curate.synthetic.make_demos`, held-out seeds);
* real-like clean recordings: 4 return-home 6-D arm demos and 100 26-D teleop demos with per-demo offsets
  and pace: the fraction of frames with w < 0.5, and how far the repaired labels are from the operator's
  noise-free command against the recorded ones (do no harm: at most about 1).

Every check forces the phase (``time`` unless stated) so that it measures trust, not the phase estimator.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from pacer_curate.config import CurationConfig
from pacer_curate.metrics import detection_metrics
from pacer_curate.pipeline import curate
from pacer_curate.synthetic import make_demos as project_demos

from .simulator import Regime, make_demos, return_home_demos, teleop_demos

CHECK_SEEDS = (11, 12, 13)
"""Seeds of the checks; none of them was used to choose the default."""


def _weights(state, action, episode, config: CurationConfig, frame_index=None) -> np.ndarray:
    return curate(state, action, episode, config, frame_index=frame_index).weight


def _clean_frames(state, action, episode, config: CurationConfig, frame_index) -> dict[str, float]:
    """w >= 0.9 and w < 0.5 shares, and the labels' change mean ||y* - a|| / mean ||a||, on slip-free data."""
    res = curate(state, action, episode, config, frame_index=frame_index)
    w = res.weight
    change = np.linalg.norm(res.target - action, axis=1).mean() / np.linalg.norm(action, axis=1).mean()
    return {"w>=0.9": np.mean(w >= 0.9), "w<0.5": np.mean(w < 0.5), "label change": change}


def clean_calibration(config: CurationConfig, seeds=CHECK_SEEDS, dims=(2, 7, 14, 26)) -> dict[str, dict]:
    """Per generator and dimension, on slip-free data: the shares of frames with w >= 0.9 and w < 0.5, and
    how much the repair moves the labels (mean ||y* - a|| over mean ||a||; do no harm: near 0)."""
    out: dict[str, dict] = {}
    for dim in dims:
        for name, make in (
            (
                "synthetic.make_demos",
                lambda s, dim=dim: project_demos(n_demos=10, dim=dim, segments_per_demo=(0, 0), seed=s),
            ),
            ("regime simulator", lambda s, dim=dim: make_demos(Regime(dim=dim, corrupted_fraction=0.0), s)),
        ):
            per_seed = []
            for s in seeds:
                d = make(s)
                per_seed.append(_clean_frames(d.state, d.action, d.episode_index, config, d.frame_index))
            out[f"{name} {dim}-D"] = {k: float(np.mean([r[k] for r in per_seed])) for k in per_seed[0]}
    return out


def detection(config: CurationConfig, seeds=CHECK_SEEDS, sizes=(20, 200)) -> dict[str, dict]:
    """AUROC / precision / recall of w against the planted segments of the project's generator."""
    out: dict[str, dict] = {}
    for n in sizes:
        rows = []
        for s in seeds if n <= 20 else seeds[:1]:
            d = project_demos(n_demos=n, dim=2, seed=s)
            w = _weights(d.state, d.action, d.episode_index, config, d.frame_index)
            rows.append(detection_metrics(w, d.corrupted))
        out[f"{n} demos"] = {
            k: float(np.mean([r[k] for r in rows])) for k in ("auroc", "precision", "recall")
        }
    return out


def _real_like_frames(recording: tuple[np.ndarray, ...], config: CurationConfig) -> dict[str, float]:
    """w shares and the labels' error on one clean real-like recording (state, action, episode, command).

    ``label error``: mean ||y* - c|| over the raw labels' mean ||a - c||, c the operator's noise-free
    command; 1 = the repaired labels are as far from what the operator meant as the recorded ones (do no
    harm), above 1 = the repair moved them away from it (toward the other demos)."""
    state, action, episode, command = recording
    res = curate(state, action, episode, config)
    w = res.weight
    error = (
        np.linalg.norm(res.target - command, axis=1).mean() / np.linalg.norm(action - command, axis=1).mean()
    )
    return {"w<0.5": float(np.mean(w < 0.5)), "w>=0.9": float(np.mean(w >= 0.9)), "label error": float(error)}


REAL_LIKE = (
    ("4 return-home demos, 6-D", lambda s: return_home_demos(4, 6, s, with_command=True), True),
    ("100 teleop demos, 26-D", lambda s: teleop_demos(100, 26, s, with_command=True), False),
)
"""The clean real-like recordings of the checks: (name, maker of one seed's recording, whether every check
seed runs it; the 100-demo one runs on the first seed only)."""


def real_like(config: CurationConfig, seeds=CHECK_SEEDS, quick: bool = False) -> dict[str, dict]:
    """On the clean real-like recordings (time phase): the shares of frames with w < 0.5 and w >= 0.9,
    and the labels' error against the operator's noise-free command relative to the raw labels'
    (:func:`_real_like_frames`); ``quick``: the small recording on one seed."""
    out: dict[str, dict] = {}
    for name, make, every_seed in REAL_LIKE[:1] if quick else REAL_LIKE:
        per_seed = [_real_like_frames(make(s), config) for s in (seeds if every_seed else seeds[:1])]
        out[name] = {k: float(np.mean([r[k] for r in per_seed])) for k in per_seed[0]}
    return out


def run_checks(configs: dict[str, CurationConfig], quick: bool = False) -> dict:
    """All checks for each named config; ``quick`` uses one seed, fewer dimensions and no 200-demo set."""
    seeds = CHECK_SEEDS[:1] if quick else CHECK_SEEDS
    dims = (2, 14) if quick else (2, 7, 14, 26)
    sizes = (20,) if quick else (20, 200)
    out: dict = {}
    for name, cfg in configs.items():
        t0 = time.perf_counter()
        out[name] = {
            "clean": clean_calibration(cfg, seeds, dims),
            "detection": detection(cfg, seeds, sizes),
            "real_like": real_like(cfg, seeds, quick),
            "config": {k: v for k, v in dataclasses.asdict(cfg).items()},
        }
        out[name]["seconds"] = time.perf_counter() - t0
    return out
