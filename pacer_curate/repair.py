"""Stage 4: pseudo-labels y* that repair each action toward the consensus (paper Sec. 3.5, PSEUDOLABEL).

Steps, all vectorised over frames:
  1. debias      y1 = gamma a + (1 - gamma) alpha_a^(-i)[b],  gamma = 1 - lambda_debias (1 - w)
  2-3. sideways  y2 = y1_par + (1 - rho) y1_perp about the unit ribbon direction t_dir[b],
                 rho = rho_0 (1 - w) 1{state tangent}
  4. speed       s = (1 - eta) ||y2|| + eta beta_a[b],  eta = eta_0 (1 - w);  y3 = s y2 / ||y2||
  5. EMA         y*_t = (1 - kappa_t) y3_t + kappa_t y*_{t-1},  kappa_t = kappa (1 - w_t)(1 - w_{t-1})
"""

from __future__ import annotations

import numpy as np

from pacer_curate.stats import episode_runs


def choose_tangent(state: np.ndarray, action: np.ndarray, episode: np.ndarray, mode: str) -> str:
    """t_dir choice of Sec. 3.5 step 2: ``state`` when the action lives in the state's velocity space.

    ``auto`` picks the state tangent when d_a == d_x and the median cosine between a_t and the state's
    finite difference x_{t+1} - x_t (within demos) exceeds 0.5.
    """
    if mode != "auto":
        return mode
    if state.shape[1] != action.shape[1]:
        return "action"
    same = episode[1:] == episode[:-1]
    dx, a = np.diff(state, axis=0)[same], action[:-1][same]
    norms = np.linalg.norm(dx, axis=1) * np.linalg.norm(a, axis=1)
    ok = norms > 0
    if not ok.any():
        return "action"
    cosine = np.sum(dx[ok] * a[ok], axis=1) / norms[ok]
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
) -> np.ndarray:
    """Steps 1-4 for every frame.

    Args:
        action: (N, d) raw labels a; anchor: (N, d) alpha_a^(-i)[b]; weight: (N,) trust w.
        direction: (N, d) unit t_dir[b] per frame (a zero row disables the sideways step for that frame).
        beta: (N,) consensus speed beta_a[b] per frame.
        state_tangent: the indicator 1{state tangent available}; without it rho = 0 (as in the paper).

    The final rescale uses y2 / ||y2|| (exactly the raw label when w = 1) where the paper writes
    y2 / (||y2|| + eps); a zero y2 stays zero.
    """
    w = weight[:, None]
    gamma = 1.0 - lambda_debias * (1.0 - w)
    y1 = gamma * action + (1.0 - gamma) * anchor

    rho = rho_0 * (1.0 - w) if state_tangent else np.zeros_like(w)
    parallel = np.sum(y1 * direction, axis=1, keepdims=True) * direction
    y2 = parallel + (1.0 - rho) * (y1 - parallel)

    eta = eta_0 * (1.0 - w)
    norm = np.linalg.norm(y2, axis=1, keepdims=True)
    speed = (1.0 - eta) * norm + eta * beta[:, None]
    scale = np.divide(speed, norm, out=np.ones_like(norm), where=norm > 0)
    return y2 * scale


def ema_smooth(target: np.ndarray, weight: np.ndarray, episode: np.ndarray, kappa: float) -> np.ndarray:
    """Step 5: EMA within each demo, stronger where consecutive frames both have low trust.

    kappa_t = kappa (1 - w_t)(1 - w_{t-1}) and kappa_0 = 0 at a demo's first frame. Only runs of frames with
    kappa_t > 0 need the recursion; they are advanced together, one position per iteration, so the loop
    length is the longest such run, not the number of frames.
    """
    if kappa == 0.0:
        return target.copy()
    starts, _ = episode_runs(episode)
    k = kappa * (1.0 - weight) * (1.0 - np.r_[1.0, weight[:-1]])
    k[starts] = 0.0
    out = target.copy()
    active = k > 0
    # position of each active frame within its run of consecutive active frames (1, 2, ...)
    run_id = np.cumsum(~active)
    position = np.where(active, np.arange(len(k)) - np.searchsorted(run_id, run_id, side="left"), 0)
    for p in range(1, int(position.max(initial=0)) + 1):
        rows = np.flatnonzero(position == p)
        out[rows] = (1.0 - k[rows, None]) * target[rows] + k[rows, None] * out[rows - 1]
    return out
