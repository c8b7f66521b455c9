"""Many small policies trained at once: K independent 2x128 MLPs stacked into one batched network.

Each model k has its own data (states, labels, per-frame weights), normalisation, initialisation seed and
minibatch stream; the K models share nothing but the tensors they are stacked in. The loss and optimiser
are those of the project's ``pacer`` LeRobot policy (paper Sec. 3.5, Appendix B): states and labels
normalised with the dataset's state and *raw-action* mean/std, L = (1/B) sum_i w_i Huber(f(x_i) - y_i)
(Huber averaged over action dimensions, delta 1 in normalised units), Adam 1e-3, gradient clipping to a
global norm of 1 per model, ReLU MLP with two hidden layers of 128. Only the batch size differs (512
frames sampled per step instead of the whole dataset), to keep the grid cheap.

Adam's update is elementwise, so K models stacked in one parameter tensor train exactly as K separate
Adams would; clipping is computed per model. The gradients are written out by hand (:func:`_gradients`,
the chain rule of the three layers, checked against autograd in ``tests/recipes/test_regimes.py``): that
skips autograd's bookkeeping and runs the thin products of the output layer in the orientation in which
a batched GEMM is fast ((d, 128) x (128, B) instead of (B, 128) x (128, d)), about 10% off a step (36
models: 49 -> 45 ms, one AMD EPYC core); the three 128 x 128 products are the rest. Every activation and
gradient is written into buffers allocated once (:class:`_Workspace`), which took a third off a step.

Models that share a seed (the rows of one dataset) start from the same initial weights and draw the same
minibatch positions, so the comparison between rows is paired (common random numbers) and not blurred by
initialisation luck.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass
class Job:
    """One model: its training data and seed."""

    state: np.ndarray  # (N, d_x)
    label: np.ndarray  # (N, d_a)
    weight: np.ndarray  # (N,)
    raw_action: np.ndarray  # (N, d_a): the normalisation statistics come from the executed actions
    seed: int


@dataclass
class Policies:
    """K trained MLPs at one budget, with their normalisation (numpy arrays, float32)."""

    params: list[np.ndarray]  # W1 (K, dx, H), b1 (K, 1, H), W2, b2, W3 (K, H, da), b3 (K, 1, da)
    x_mean: np.ndarray  # (K, 1, dx)
    x_std: np.ndarray
    a_mean: np.ndarray  # (K, 1, da)
    a_std: np.ndarray

    def act(self, x: torch.Tensor) -> torch.Tensor:
        """Actions (K, R, da) for states (K, R, dx), in physical units."""
        w1, b1, w2, b2, w3, b3 = (torch.from_numpy(p) for p in self.params)
        xn = (x - torch.from_numpy(self.x_mean)) / torch.from_numpy(self.x_std)
        h = torch.relu(torch.baddbmm(b1, xn, w1))
        h = torch.relu(torch.baddbmm(b2, h, w2))
        out = torch.baddbmm(b3, h, w3)
        return out * torch.from_numpy(self.a_std) + torch.from_numpy(self.a_mean)


def _init(
    k: int, fan_in: int, fan_out: int, seeds: list[int], salt: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """torch.nn.Linear's default init, U(-1/sqrt(fan_in), 1/sqrt(fan_in)), seeded per model."""
    bound = 1.0 / np.sqrt(fan_in)
    ws, bs = [], []
    for s in seeds:
        g = np.random.default_rng([s, salt])
        ws.append(g.uniform(-bound, bound, (fan_in, fan_out)))
        bs.append(g.uniform(-bound, bound, (1, fan_out)))
    return (
        torch.tensor(np.stack(ws), dtype=torch.float32),
        torch.tensor(np.stack(bs), dtype=torch.float32),
    )


class _Workspace:
    """The step's activations, gradients and Adam scratch, allocated once and overwritten every step.

    A step of 10 models at batch 512 makes about twenty (10, 512, 128) tensors; allocating them afresh each
    step cost more than the 128 x 128 products themselves on the AMD EPYC VM (fresh pages, cold caches:
    a ReLU over one of them took 3-4 ms inside the loop against 0.1 ms on a reused buffer). Writing into
    these buffers (``out=``, in-place ops) runs the same kernels on the same operands, so the floats are
    those of the allocating version to the last bit; a 1,000-step run of 10 models took 14-16 s instead
    of 20-26 s.
    """

    def __init__(self, params: list[torch.Tensor], rows: int) -> None:
        """Buffers for a step over ``rows`` frames per model."""
        k, hidden, da = params[0].shape[0], params[0].shape[2], params[4].shape[2]
        self.h1, self.h2, self.g1, self.g2 = (torch.empty(k, rows, hidden) for _ in range(4))
        self.pred_t = torch.empty(k, da, rows)  # the output layer's product, (da, B) per model
        self.gw3_t = torch.empty(k, da, hidden)
        self.grads = [torch.empty_like(p) for p in params]
        self.scratch = [torch.empty_like(p) for p in params]


def _gradients(
    params: list[torch.Tensor],
    x: torch.Tensor,
    y: torch.Tensor,
    w: torch.Tensor,
    delta: float,
    ws: _Workspace,
) -> list[torch.Tensor]:
    """Gradients of L_k = (1/B) sum_i w_i mean_a Huber_delta(f_k(x_i) - y_i) for every model k at once.

    ``x`` (K, B, dx), ``y`` (K, B, da), ``w`` (K, B); returns the gradients in the order of ``params``
    (W1, b1, W2, b2, W3, b3), written into ``ws.grads`` (valid until the next call). Huber's derivative
    is clamp(r, -delta, delta); ReLU's passes where h > 0.
    """
    w1, b1, w2, b2, w3, b3 = params
    gw1, gb1, gw2, gb2, gw3, gb3 = ws.grads
    h1 = torch.baddbmm(b1, x, w1, out=ws.h1).relu_()
    h2 = torch.baddbmm(b2, h1, w2, out=ws.h2).relu_()
    # the output layer as (da, H) x (H, B): the thin GEMM in its fast orientation
    pred_t = torch.baddbmm(b3.transpose(1, 2), w3.transpose(1, 2), h2.transpose(1, 2), out=ws.pred_t)
    g3 = (pred_t.transpose(1, 2) - y).clamp_(-delta, delta).mul_(w[..., None] / (y.shape[1] * y.shape[2]))
    gw3.copy_(torch.bmm(g3.transpose(1, 2), h2, out=ws.gw3_t).transpose(1, 2))  # (da, B) x (B, H)
    # grad where h > 0, else 0 (autograd's own ReLU-backward kernel), in place
    relu_backward = torch.ops.aten.threshold_backward.grad_input
    g2 = relu_backward(torch.bmm(g3, w3.transpose(1, 2), out=ws.g2), h2, 0.0, grad_input=ws.g2)
    torch.bmm(h1.transpose(1, 2), g2, out=gw2)
    g1 = relu_backward(torch.bmm(g2, w2.transpose(1, 2), out=ws.g1), h1, 0.0, grad_input=ws.g1)
    torch.bmm(x.transpose(1, 2), g1, out=gw1)
    for g, gb in ((g1, gb1), (g2, gb2), (g3, gb3)):
        torch.sum(g, 1, keepdim=True, out=gb)
    return ws.grads


def _adam_step(
    params: list[torch.Tensor],
    grads: list[torch.Tensor],
    moments: list[tuple[torch.Tensor, torch.Tensor]],
    coef: torch.Tensor,
    step: int,
    lr: float,
    scratch: list[torch.Tensor],
    betas: tuple[float, float] = (0.9, 0.999),
    eps: float = 1e-8,
) -> None:
    """torch.optim.Adam's update (default options) on gradients scaled by the per-model clip ``coef``.

    Scales ``grads`` in place; ``scratch`` holds one buffer shaped like each parameter.
    """
    b1, b2 = betas
    c1, c2 = 1 - b1**step, 1 - b2**step
    for p, g, (m, v), tmp in zip(params, grads, moments, scratch, strict=True):
        g.mul_(coef.view(-1, *([1] * (p.dim() - 1))))
        m.mul_(b1).add_(g, alpha=1 - b1)
        v.mul_(b2).addcmul_(g, g, value=1 - b2)
        p.addcdiv_(m, torch.div(v, c2, out=tmp).sqrt_().add_(eps), value=-lr / c1)


def train(
    jobs: list[Job],
    budgets: tuple[int, ...] = (250, 2000),
    *,
    batch: int | None = 512,
    hidden: int = 128,
    lr: float = 1e-3,
    clip: float = 1.0,
    huber_delta: float = 1.0,
) -> dict[int, Policies]:
    """Train all ``jobs`` together; return the policies after each number of steps in ``budgets``.

    ``batch`` frames are drawn uniformly (with replacement) from each model's own data per step; ``None``
    uses every frame of every model each step (full batch). A budget of 0 returns the initial weights.
    """
    k = len(jobs)
    dx, da = jobs[0].state.shape[1], jobs[0].label.shape[1]
    n_max = max(len(j.state) for j in jobs)
    sizes = torch.tensor([len(j.state) for j in jobs], dtype=torch.float32)

    def pad(a: np.ndarray) -> np.ndarray:
        out = np.zeros((n_max,) + a.shape[1:], dtype=np.float32)
        out[: len(a)] = a
        return out

    x_mean = np.stack([j.state.mean(0, keepdims=True) for j in jobs]).astype(np.float32)
    x_std = np.stack([j.state.std(0, keepdims=True) + 1e-8 for j in jobs]).astype(np.float32)
    a_mean = np.stack([j.raw_action.mean(0, keepdims=True) for j in jobs]).astype(np.float32)
    a_std = np.stack([j.raw_action.std(0, keepdims=True) + 1e-8 for j in jobs]).astype(np.float32)
    xs = torch.from_numpy(np.stack([pad(j.state) for j in jobs]))
    ys = torch.from_numpy(np.stack([pad(j.label) for j in jobs]))
    ws = torch.from_numpy(np.stack([pad(j.weight) for j in jobs]))
    xs = (xs - torch.from_numpy(x_mean)) / torch.from_numpy(x_std)
    ys = (ys - torch.from_numpy(a_mean)) / torch.from_numpy(a_std)

    seeds = [j.seed for j in jobs]
    groups = torch.from_numpy(np.unique(seeds, return_inverse=True)[1].astype(np.int64))
    w1, b1 = _init(k, dx, hidden, seeds, 1)
    w2, b2 = _init(k, hidden, hidden, seeds, 2)
    w3, b3 = _init(k, hidden, da, seeds, 3)
    params = [w1, b1, w2, b2, w3, b3]
    moments = [(torch.zeros_like(p), torch.zeros_like(p)) for p in params]
    # one minibatch stream per seed, drawn from that seed alone: a model's training does not depend on
    # which other rows or seeds share the run
    distinct = np.unique(seeds)
    gens = [
        torch.Generator().manual_seed(int(np.random.default_rng([int(s), 4]).integers(2**31)))
        for s in distinct
    ]
    rows = torch.arange(k)[:, None]
    out: dict[int, Policies] = {}
    if 0 in budgets:
        out[0] = Policies([p.numpy().copy() for p in params], x_mean, x_std, a_mean, a_std)
    work = _Workspace(params, n_max if batch is None else batch)
    full_w = ws * (torch.arange(n_max)[None, :] < sizes[:, None]) * (n_max / sizes[:, None])
    for step in range(1, max(budgets) + 1):
        if batch is None:
            xb, yb, wb = xs, ys, full_w  # padding rows get weight 0; the mean is over each model's frames
        else:
            # models with the same seed share their minibatch draws (common random numbers)
            u = torch.stack([torch.rand(batch, generator=g) for g in gens])[groups]
            idx = (u * sizes[:, None]).long()
            xb, yb, wb = xs[rows, idx], ys[rows, idx], ws[rows, idx]
        grads = _gradients(params, xb, yb, wb, huber_delta, work)
        sq = sum(
            (torch.mul(g, g, out=t).flatten(1).sum(1) for g, t in zip(grads, work.scratch, strict=True)),
            torch.zeros(k),
        )  # the floats of sum(g.pow(2)...)
        coef = torch.clamp(clip / (sq.sqrt() + 1e-6), max=1.0)  # per-model global-norm clipping
        _adam_step(params, grads, moments, coef, step, lr, work.scratch)
        if step in budgets:
            out[step] = Policies([p.numpy().copy() for p in params], x_mean, x_std, a_mean, a_std)
    return out
