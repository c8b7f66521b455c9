"""Continuous-action ILEED (Appendix A.1): Gaussian-mixture policy with learned demonstrator expertise."""

import math

import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION
from torch import Tensor, nn

from .configuration_pacer_ileed import PacerIleedConfig
from .curated import EPISODE_KEY, reject_replaced_action
from .networks import make_mlp, state_vector


def mixture_log_likelihood(
    action: Tensor, logits: Tensor, mu: Tensor, log_std: Tensor, rho: Tensor
) -> Tensor:
    """log sum_m pi_m N(a; mu_m, diag(sigma_m^2) / rho^2), (B,).

    Per component (Appendix A.1):
    -1/2 [d log 2pi + log|Sigma| - 2 d log rho + rho^2 (a - mu)^T Sigma^-1 (a - mu)].
    action (B, d), logits (B, M), mu / log_std (B, M, d), rho (B,).
    """
    d = action.shape[-1]
    rho = rho[:, None]
    maha = (((action[:, None, :] - mu) / log_std.exp()) ** 2).sum(dim=-1)  # (B, M)
    log_det = 2.0 * log_std.sum(dim=-1)
    log_n = -0.5 * (d * math.log(2 * math.pi) + log_det - 2 * d * rho.log() + rho**2 * maha)
    return torch.logsumexp(F.log_softmax(logits, dim=-1) + log_n, dim=-1)


class PacerIleedPolicy(PreTrainedPolicy):
    """Backbone -> {pi(s), mu(s), sigma(s)}; rho(s, i) = sigmoid(<f_phi(s), omega_i>) in [rho_min, 1]."""

    config_class = PacerIleedConfig
    name = "pacer_ileed"

    def __init__(self, config: PacerIleedConfig, dataset_meta=None, **kwargs):
        super().__init__(config)
        config.validate_features()
        reject_replaced_action(dataset_meta, config.type)
        if dataset_meta is not None:
            if config.num_demos is None:
                config.num_demos = int(dataset_meta.total_episodes)
            elif dataset_meta.total_episodes > config.num_demos:
                raise ValueError(
                    f"this ILEED policy has {config.num_demos} demo identities but the dataset has "
                    f"{dataset_meta.total_episodes} episodes: train a new pacer_ileed on it instead of "
                    "fine-tuning"
                )
        if config.num_demos is None:
            raise ValueError(
                "pacer_ileed needs the number of demonstrations: build it with the dataset "
                "(make_policy(cfg, ds_meta=...)) or set --policy.num_demos"
            )
        self.config = config
        h, m, d_a, k = config.hidden_dim, config.n_components, config.action_dim, config.embed_dim
        self.backbone = nn.Sequential(make_mlp(config.state_dim, h, h, config.n_hidden_layers - 1), nn.ReLU())
        self.logits_head = nn.Linear(h, m)
        self.mu_head = nn.Linear(h, m * d_a)
        self.log_std_head = nn.Linear(h, m * d_a)
        self.embed = make_mlp(config.state_dim, k, h, 1)  # f_phi
        self.omega = nn.Embedding(config.num_demos, k)
        nn.init.normal_(self.omega.weight, std=1.0 / math.sqrt(k))
        self.dynamics = make_mlp(k + d_a, k, h, 1)  # z_{t+1} from (z_t, a_t)
        self.register_buffer("train_step", torch.zeros((), dtype=torch.long))

    # --- model pieces ------------------------------------------------------------------------------------
    def mixture(self, state: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """(logits (B, M), mu (B, M, d_a), log_std (B, M, d_a))."""
        feat = self.backbone(state)
        shape = (state.shape[0], self.config.n_components, self.config.action_dim)
        log_std = self.log_std_head(feat).view(shape).clamp(self.config.min_log_std, self.config.max_log_std)
        return self.logits_head(feat), self.mu_head(feat).view(shape), log_std

    def expertise(self, state: Tensor, demo: Tensor) -> Tensor:
        """rho(s, i) = clamp(sigmoid(<f_phi(s), omega_i>), rho_min, 1), (B,)."""
        score = (self.embed(state) * self.omega(demo)).sum(dim=-1)
        return torch.sigmoid(score).clamp(self.config.rho_min, 1.0)

    @property
    def in_warmup(self) -> bool:
        return int(self.train_step) < self.config.warmup_steps

    # --- LeRobot policy API ------------------------------------------------------------------------------
    def get_optim_params(self) -> dict:
        return self.parameters()

    def reset(self) -> None:
        """Stateless policy: nothing to clear."""

    def update(self) -> None:
        """Called by lerobot-train after every optimiser step: counts updates for the warm-up switch."""
        self.train_step += 1

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """(B, 1, d_a): the mixture mean sum_m pi_m mu_m."""
        self.eval()
        state = state_vector(batch, self.config.state_keys)
        if state.dim() == 3:
            state = state[:, 0]
        logits, mu, _ = self.mixture(state)
        return (F.softmax(logits, dim=-1)[..., None] * mu).sum(dim=1).unsqueeze(1)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        return self.predict_action_chunk(batch)[:, 0]

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean") -> tuple[Tensor, dict]:
        """Mixture NLL / d_a (rho = 1 in warm-up) + aux_weight * latent-dynamics Smooth-L1 (joint)."""
        states = state_vector(batch, self.config.state_keys)  # (B, 2, d_x): s_t, s_{t+1}
        if states.dim() != 3 or states.shape[1] < 2:
            raise ValueError(
                f"pacer_ileed expects (batch, 2, dim) states (s_t, s_t+1), got {tuple(states.shape)}: "
                "train it with lerobot-train (observation_delta_indices=[0, 1])"
            )
        state, next_state = states[:, 0], states[:, 1]
        action = batch[ACTION].float()
        if action.dim() == 3:
            action = action[:, 0]
        logits, mu, log_std = self.mixture(state)
        warmup = self.in_warmup
        if warmup:
            rho = torch.ones(state.shape[0], device=state.device)
        else:
            rho = self.expertise(state, batch[EPISODE_KEY].reshape(-1).long())
        nll = -mixture_log_likelihood(action, logits, mu, log_std, rho) / self.config.action_dim
        per_sample = nll
        info = {"nll": float(nll.detach().mean()), "rho": float(rho.detach().mean()), "warmup": float(warmup)}
        if not warmup:
            z, z_next = self.embed(state), self.embed(next_state).detach()
            pred = self.dynamics(torch.cat([z, action], dim=-1))
            aux = F.smooth_l1_loss(pred, z_next, reduction="none").mean(dim=-1)
            pad = batch.get(f"{self.config.state_keys[0]}_is_pad")
            if pad is not None and pad.dim() == 2:
                aux = aux * (~pad[:, 1].bool())
            per_sample = nll + self.config.aux_weight * aux
            info["aux"] = float(aux.detach().mean())
        if reduction == "none":
            return per_sample, info
        if reduction != "mean":
            raise ValueError(f"unknown reduction '{reduction}': use 'mean' or 'none'")
        return per_sample.mean(), info
