"""Stage 4: pseudo-labels y* that repair each action toward the consensus (paper Sec. 3.5, PSEUDOLABEL).

Steps, all vectorised over frames (w is the repair's strength: the trust itself in the paper; the default's
w_r of ``--repair-deadzone``, pipeline._curate_group, is not in the paper):
  1. debias      y1 = gamma a + (1 - gamma) alpha_a^(-i)[b],  gamma = 1 - lambda_debias (1 - w)
  2-3. sideways  y2 = y1_par + (1 - rho) y1_perp about the unit ribbon direction t_dir[b],
                 rho = rho_0 (1 - w) 1{state tangent}
  4. speed       s = (1 - eta) ||y2|| + eta beta_a[b],  eta = eta_0 (1 - w);  y3 = s y2 / ||y2||
  5. EMA         y*_t = (1 - kappa_t) y3_t + kappa_t y*_{t-1},  kappa_t = kappa (1 - w_t)(1 - w_{t-1})

Every step is a per-frame map, so the frames are processed in blocks of :data:`BLOCK_ELEMENTS` values with
in-place arithmetic: the temporaries are a few blocks, not (N, d) arrays, and the floats are the same as
one vectorised pass (each row's arithmetic does not depend on the other rows).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from pacer_curate.stats import episode_runs

BLOCK_ELEMENTS = 1 << 20
"""Values (frames x dims) per block of the per-frame maps (8 MB of float64)."""


def row_blocks(n: int, d: int, elements: int = BLOCK_ELEMENTS) -> Iterator[slice]:
    """Consecutive row slices of an (n, d) array with about ``elements`` values each."""
    step = max(1, elements // max(d, 1))
    for lo in range(0, n, step):
        yield slice(lo, min(lo + step, n))


def choose_tangent(state: np.ndarray, action: np.ndarray, episode: np.ndarray, mode: str) -> str:
    """t_dir choice of Sec. 3.5 step 2: ``state`` when the action lives in the state's velocity space.

    ``auto`` picks the state tangent when d_a == d_x and the median cosine between a_t and the state's
    finite difference x_{t+1} - x_t (within demos) exceeds 0.5.
    """
    if mode != "auto":
        return mode
    if state.shape[1] != action.shape[1]:
        return "action"
    same = np.flatnonzero(episode[1:] == episode[:-1])  # t with x_{t+1} in the same demo
    cosines = []
    for block in row_blocks(same.size, state.shape[1]):
        t = same[block]
        dx, a = state[t + 1] - state[t], action[t]
        norms = np.linalg.norm(dx, axis=1) * np.linalg.norm(a, axis=1)
        ok = norms > 0
        cosines.append(np.sum(dx[ok] * a[ok], axis=1) / norms[ok])
    cosine = np.concatenate(cosines) if cosines else np.zeros(0)
    if cosine.size == 0:
        return "action"
    return "state" if np.median(cosine) > 0.5 else "action"


def pseudo_labels(
    action: np.ndarray,
    anchor: np.ndarray,
    weight: np.ndarray,
    direction: np.ndarray,
    beta: np.ndarray,
    *,
    lambda_debias: float,
    rho_0: float,
    eta_0: float,
    state_tangent: bool,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Steps 1-4 for every frame.

    Args:
        action: (N, d) raw labels a; anchor: (N, d) alpha_a^(-i)[b]; weight: (N,) repair strength w (the
            trust, or w_r of ``--repair-deadzone``).
        direction: (N, d) unit t_dir[b] per frame (a zero row disables the sideways step for that frame).
        beta: (N,) consensus speed beta_a[b] per frame.
        state_tangent: the indicator 1{state tangent available}; without it rho = 0 (as in the paper).
        out: (N, d) float64 array for the result (default: a new one); it may be ``action`` itself.

    The final rescale uses y2 / ||y2|| (exactly the raw label when w = 1) where the paper writes
    y2 / (||y2|| + eps); a zero y2 stays zero.
    """
    action = np.asarray(action, dtype=np.float64)
    n, d = action.shape
    anchor, direction = np.broadcast_to(anchor, (n, d)), np.broadcast_to(direction, (n, d))
    weight, beta = np.broadcast_to(weight, (n,)), np.broadcast_to(beta, (n,))
    out = np.empty((n, d)) if out is None else out
    for rows in row_blocks(n, d):
        w = weight[rows, None]
        gamma = 1.0 - lambda_debias * (1.0 - w)
        y = gamma * action[rows]  # y1 = gamma a + (1 - gamma) alpha
        scratch = np.multiply(1.0 - gamma, anchor[rows])
        y += scratch

        rho = rho_0 * (1.0 - w) if state_tangent else np.zeros_like(w)
        t_dir = direction[rows]
        np.multiply(y, t_dir, out=scratch)
        parallel = np.multiply(np.sum(scratch, axis=1, keepdims=True), t_dir, out=scratch)
        y -= parallel  # y2 = parallel + (1 - rho) (y1 - parallel)
        np.multiply(1.0 - rho, y, out=y)
        np.add(parallel, y, out=y)

        eta = eta_0 * (1.0 - w)
        norm = np.linalg.norm(y, axis=1, keepdims=True)
        speed = (1.0 - eta) * norm + eta * beta[rows, None]
        scale = np.divide(speed, norm, out=np.ones_like(norm), where=norm > 0)
        np.multiply(y, scale, out=out[rows])
    return out


def ema_smooth(
    target: np.ndarray, weight: np.ndarray, episode: np.ndarray, kappa: float, *, copy: bool = True
) -> np.ndarray:
    """Step 5: EMA within each demo, stronger where consecutive frames both have low trust.

    kappa_t = kappa (1 - w_t)(1 - w_{t-1}) and kappa_0 = 0 at a demo's first frame. Only runs of frames with
    kappa_t > 0 need the recursion; they are advanced together, one position per iteration, so the loop
    length is the longest such run, not the number of frames. ``copy=False`` smooths ``target`` in place
    (the same floats: each frame is written once, after the frame before it).
    """
    out = target.copy() if copy else target
    if kappa == 0.0:
        return out
    starts, _ = episode_runs(episode)
    k = kappa * (1.0 - weight) * (1.0 - np.r_[1.0, weight[:-1]])
    k[starts] = 0.0
    active = k > 0
    # position of each active frame within its run of consecutive active frames (1, 2, ...)
    run_id = np.cumsum(~active)
    position = np.where(active, np.arange(len(k)) - np.searchsorted(run_id, run_id, side="left"), 0)
    for p in range(1, int(position.max(initial=0)) + 1):
        rows = np.flatnonzero(position == p)
        out[rows] = (1.0 - k[rows, None]) * out[rows] + k[rows, None] * out[rows - 1]
    return out
