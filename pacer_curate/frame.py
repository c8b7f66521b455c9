"""Stage 0 (not in the paper): the frame the consensus, trust and repair compare the actions in.

Most LeRobot arms record the action as the next joint *target* of the state they record (SO-100, Koch,
ALOHA: position control). Compared as recorded, such actions differ from demo to demo by each demo's
posture, and the consensus a_hat = alpha_a + G (x - alpha_s) must learn G = I to follow it; the ridge and
the attenuation of a fitted G do not get there, so the repair pulls clean labels toward the other demos'
postures (docs/method.md, "Demos that differ on purpose"). In the *delta* frame the stages compare
u = a - x, the step the operator asked the arm to take from where it is, and the repaired label is
y* = u* + x.

``auto`` takes the delta frame when the actions look like position targets of the state: the same
dimension, and a typical ||a - x|| well below the typical spread of the states about their median (a
velocity or torque command is not close to the state it acts on). The ribbon (``meta/pacer/ribbon.parquet``)
stays a summary of the recorded actions either way.
"""

from __future__ import annotations

import numpy as np

from pacer_curate.repair import row_blocks
from pacer_curate.schema import POSITION_TARGET_RATIO

SAMPLE_FRAMES = 100_000
"""At most about this many frames (every k-th) decide ``auto``: the medians need no more, at 1M frames."""


def _median_row_norm(values: np.ndarray, minus: np.ndarray) -> float:
    """median_t ||values_t - minus_t|| (``minus`` broadcast over rows), in blocks of rows."""
    norms = np.empty(len(values))
    for rows in row_blocks(*values.shape):
        m = minus if minus.ndim == 1 else minus[rows]
        norms[rows] = np.linalg.norm(values[rows] - m, axis=1)
    return float(np.median(norms))


def position_target_ratio(state: np.ndarray, action: np.ndarray) -> float:
    """median ||a - x|| / median ||x - median x|| (inf when the dimensions differ or the states do not move).

    About 0.01-0.05 for the next joint target of a teleoperated arm (the step of one frame against the
    workspace); of order 1 or more for a velocity, whose units and origin are not the state's.
    """
    if state.shape[1] != action.shape[1] or len(state) == 0:
        return float("inf")
    every = slice(None, None, -(-len(state) // SAMPLE_FRAMES))  # a strided sample: a verdict, not a statistic
    state, action = state[every], action[every]
    spread = _median_row_norm(state, np.median(state, axis=0))
    if spread <= 0:
        return float("inf")
    return _median_row_norm(action, state) / spread


def choose_action_frame(state: np.ndarray, action: np.ndarray, mode: str) -> str:
    """``absolute`` or ``delta`` for ``--action-frame`` ``mode`` (``auto``: :func:`position_target_ratio`
    below :data:`POSITION_TARGET_RATIO`)."""
    if mode == "delta" and state.shape[1] != action.shape[1]:
        raise ValueError(
            f"--action-frame delta compares a - x, but the actions have {action.shape[1]} dimensions and the "
            f"states {state.shape[1]}; use --action-frame absolute (or auto)"
        )
    if mode != "auto":
        return mode
    return "delta" if position_target_ratio(state, action) < POSITION_TARGET_RATIO else "absolute"
