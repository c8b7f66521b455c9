"""Entity paths and colours of the Rerun recording (documented in docs/inspect.md; keep the two in sync)."""

from __future__ import annotations

import re
from pathlib import PurePosixPath

import numpy as np

PHASE_TICKS = 1000
"""The ``phase`` timeline is a sequence: phase tau in [0, 1] times PHASE_TICKS (per mille of progress)."""

RAW = (150, 150, 150)  # demonstrated action a: grey
REPAIRED = (31, 119, 180)  # repaired target y*: blue
WEIGHT = (44, 160, 44)  # trust w: green
DOWN = (214, 39, 40)  # w < threshold: red, as in the paper's Fig. 1
THRESHOLD = (120, 120, 120)  # the threshold line
TRUTH = (148, 103, 189)  # ground-truth corrupted frames (synthetic/recipe datasets): purple crosses at w = 0
MEDIAN = (255, 127, 14)  # ribbon median alpha: orange
BAND = (255, 187, 120)  # ribbon median +- MAD: light orange
PATH_RADIUS, RIBBON_RADIUS, POINT_RADIUS = -1.0, -2.0, -5.0  # negative: UI points, whatever the scene scale
TRUSTED_LO, TRUSTED_HI = np.array([158, 202, 225]), np.array([8, 69, 148])  # path colour for w in [thr, 1]


def group_name(group: int) -> str:
    """``pooled`` for the pooled ribbon (group -1), else ``task_<index>``."""
    return "pooled" if group < 0 else f"task_{group}"


def ribbon_action(group: int, dim: str, kind: str) -> str:
    """kind: ``median`` (alpha_a), ``upper`` / ``lower`` (alpha_a +- MAD)."""
    return f"ribbon/{group_name(group)}/action/{dim}/{kind}"


def ribbon_state(group: int, dim: str) -> str:
    return f"ribbon/{group_name(group)}/state/{dim}/median"


def ribbon_magnitude(group: int, name: str) -> str:
    """name: ``beta_a`` (median action norm) or ``beta_s`` (median state speed)."""
    return f"ribbon/{group_name(group)}/magnitude/{name}"


def episode_action(episode: int, dim: str, kind: str) -> str:
    """kind: ``raw`` (a), ``repaired`` (y*) or ``downweighted`` (a at the frames with w < threshold)."""
    return f"episodes/{episode}/action/{dim}/{kind}"


def episode_state(episode: int, dim: str) -> str:
    return f"episodes/{episode}/state/{dim}"


def episode_weight(episode: int, kind: str) -> str:
    """kind: ``value`` (w), ``downweighted`` (w at the frames with w < threshold), ``threshold``, or
    ``ground_truth`` (0 at the frames marked ``ground_truth.corrupted``, when the dataset has that column)."""
    return f"episodes/{episode}/weight/{kind}"


def space_path(episode: int) -> str:
    """The episode's path in space, one segment per frame, coloured by trust."""
    return f"space/episodes/{episode}/path"


def space_position(episode: int) -> str:
    """The episode's position at the current time (follows the time cursor)."""
    return f"space/episodes/{episode}/position"


def space_ribbon(group: int) -> str:
    """The ribbon's median path alpha_s."""
    return f"space/ribbon/{group_name(group)}"


def _safe(part: str) -> str:
    """An entity path part: letters, digits, ``_``, ``-`` and ``.`` (others become ``_``)."""
    return re.sub(r"[^A-Za-z0-9_.\-]+", "_", part).strip("_") or "_"


def video_asset(rel_path: str) -> str:
    """The video file at ``rel_path`` (``videos/<key>/chunk-000/file-000.mp4``) as a static AssetVideo.

    Logged once per file; the frame references of every episode in that file point at it.
    """
    path = PurePosixPath(rel_path)
    return "/".join(_safe(part) for part in path.with_suffix("").parts)


def episode_camera(episode: int, key: str) -> str:
    """The episode's camera ``key`` (a video feature): one VideoFrameReference per frame, all 3 time lines."""
    return f"episodes/{episode}/camera/{_safe(key)}"


SUMMARY_MEAN_WEIGHT = "summary/mean_weight"
SUMMARY_FRACTION_DOWN = "summary/fraction_downweighted"
SUMMARY_TEXT = "summary/worst_episodes"


def trust_colours(weight: np.ndarray, threshold: float) -> np.ndarray:
    """(N, 3) uint8: red below the threshold, light to dark blue from the threshold to w = 1."""
    weight = np.asarray(weight, dtype=np.float64)
    span = max(1.0 - threshold, 1e-9)
    frac = np.clip((weight - threshold) / span, 0.0, 1.0)[:, None]
    colours = TRUSTED_LO + frac * (TRUSTED_HI - TRUSTED_LO)
    colours[weight < threshold] = DOWN
    return colours.round().astype(np.uint8)
