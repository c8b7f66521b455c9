"""The five policies of the plugin (LeRobot resolves `<Name>Policy` here from `<Name>Config`).

    WeightedMlpPolicy          MLP, loss (1/B) sum_i w_i Huber(f(x_i) - y_i); subclasses pick w and y
    +-- PacerPolicy            pacer:       w = pacer.weight or 1 (use_weights), y = pacer.action (Sec. 3.5)
    +-- PacerBcPolicy          pacer_bc:    w = 1, y = action (Appendix A.1)
    +-- PacerWbcPolicy         pacer_wbc:   w = per-demo 1 - corruption mass, y = action (Appendix A.1)
    PacerBcrnnPolicy           pacer_bcrnn: GRU over state windows, MSE (Appendix A.1)
    PacerIleedPolicy           pacer_ileed: Gaussian mixture with demonstrator expertise (Appendix A.1)

Every `forward(batch, reduction)` returns the (B,) per-sample losses for `reduction="none"` (what
`lerobot-train --sample_weighting.*` calls) and their mean for `reduction="mean"`.
"""

import logging
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION
from torch import Tensor, nn

from pacer_curate.config import repaired_labels_need_weights
from pacer_curate.curation import CurationReport
from pacer_curate.schema import CORRUPTED, CURATION_PATH, TARGET, WEIGHT

from .configuration_pacer import (
    PacerBcConfig,
    PacerBcrnnConfig,
    PacerConfig,
    PacerIleedConfig,
    PacerMlpConfig,
    PacerWbcConfig,
)
from .curated import (
    EPISODE,
    INDEX,
    FrameLabels,
    missing_columns_message,
    normalise_like_action,
    read_frame_columns,
    reject_replaced_action,
    require_columns,
)

Labels = tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]
"""(index (N,), weight (N,) or None, normalised target (N, d_a) or None) of every frame."""


# --- building blocks -----------------------------------------------------------------------------------
def make_mlp(in_dim: int, out_dim: int, hidden_dim: int, n_hidden_layers: int) -> nn.Sequential:
    """`n_hidden_layers` Linear+ReLU layers of width `hidden_dim`, then a linear head."""
    layers: list[nn.Module] = []
    width = in_dim
    for _ in range(n_hidden_layers):
        layers += [nn.Linear(width, hidden_dim), nn.ReLU()]
        width = hidden_dim
    layers.append(nn.Linear(width, out_dim))
    return nn.Sequential(*layers)


def state_vector(batch: dict[str, Tensor], keys: list[str]) -> Tensor:
    """Concatenate the (already normalised) vector observations along the last axis."""
    missing = [key for key in keys if key not in batch]
    if missing:
        raise KeyError(f"observation key(s) {missing} missing from the batch (expected {keys})")
    return torch.cat([batch[key].float() for key in keys], dim=-1)


def reduce_loss(per_sample: Tensor, info: dict, reduction: str) -> tuple[Tensor, dict]:
    """`reduction="none"`: the (B,) per-sample losses; `"mean"`: their mean."""
    if reduction == "none":
        return per_sample, info
    if reduction != "mean":
        raise ValueError(f"unknown reduction '{reduction}': use 'mean' or 'none'")
    return per_sample.mean(), info


if TYPE_CHECKING:
    # Type checkers see the mixin as the `PreTrainedPolicy` it is always combined with (for its
    # `super().__init__(config)` and `self.parameters()`). At run time it is a plain mixin:
    # `PreTrainedPolicy` refuses a subclass without a `config_class` and a `name`.
    from lerobot.policies.pretrained import PreTrainedPolicy as _MixinBase
else:
    _MixinBase = object


class PolicyConstruction(_MixinBase):
    """What every policy here does on construction (a mixin, listed before `PreTrainedPolicy`).

    Check the config's vector features, refuse a dataset whose `action` holds the repaired targets
    (`--replace-action`) unless the policy trains on those targets anyway, then `build_modules`.
    """

    def __init__(self, config: Any, dataset_meta: Any = None, dataset_stats: Any = None, **kwargs):
        super().__init__(config)
        config.validate_features()
        if not self.trains_on_repaired_targets:
            reject_replaced_action(dataset_meta, config.type)
        self.build_modules(config, dataset_meta, dataset_stats)

    def build_modules(self, config: Any, dataset_meta: Any, dataset_stats: Any) -> None:
        """Create the networks (and whatever else the policy keeps) from the checked `config`."""
        raise NotImplementedError

    @property
    def trains_on_repaired_targets(self) -> bool:
        """False for the baselines, which must see the executed actions."""
        return False

    def get_optim_params(self) -> dict:
        return self.parameters()


# --- the weighted-Huber MLP family -----------------------------------------------------------------------
class WeightedMlpPolicy(PolicyConstruction, PreTrainedPolicy):
    """f(x) = MLP(normalised state) -> normalised action; loss (1/B) sum_i w_i Huber(f(x_i) - y_i).

    Subclasses only say where the per-frame weights and targets come from (`frame_labels`).
    """

    config_class = PacerMlpConfig
    name = "pacer_mlp"

    def build_modules(self, config: PacerMlpConfig, dataset_meta: Any, dataset_stats: Any) -> None:
        self.net = make_mlp(config.state_dim, config.action_dim, config.hidden_dim, config.n_hidden_layers)
        self.labels: FrameLabels | None = None
        if dataset_meta is not None:
            index, weight, target = self.frame_labels(dataset_meta, dataset_stats)
            if weight is not None or target is not None:
                if index is None:
                    raise ValueError(
                        f"{type(self).__name__}.frame_labels gave weights/targets without an index"
                    )
                self.labels = FrameLabels(index, weight, target)

    # --- where weights and targets come from -------------------------------------------------------
    def frame_labels(self, dataset_meta: Any, dataset_stats: Any) -> Labels:
        """Per-frame weights and targets; None means unit weights / the batch's own (normalised) `action`."""
        return None, None, None

    @property
    def needs_labels(self) -> bool:
        return False

    # --- LeRobot policy API ----------------------------------------------------------------------------
    def reset(self) -> None:
        """Stateless policy: nothing to clear."""

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """(B, 1, d_a) normalised action (the postprocessor unnormalises it)."""
        self.eval()
        return self.net(state_vector(batch, self.config.state_keys)).unsqueeze(1)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        return self.predict_action_chunk(batch)[:, 0]

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean") -> tuple[Tensor, dict]:
        """Weighted Huber loss; `reduction="none"` gives the (B,) per-sample losses w_i * Huber_i."""
        pred = self.net(state_vector(batch, self.config.state_keys))
        weight, target = self._labels_for(batch)
        if target is None:
            target = batch[ACTION].float()
        huber = F.huber_loss(pred, target, reduction="none", delta=self.config.huber_delta).mean(dim=-1)
        per_sample = huber if weight is None else weight * huber
        info = {"huber": float(huber.detach().mean())}
        if weight is not None:
            info["mean_weight"] = float(weight.detach().mean())
        return reduce_loss(per_sample, info, reduction)

    def _labels_for(self, batch: dict[str, Tensor]) -> tuple[Tensor | None, Tensor | None]:
        if not self.needs_labels:
            return None, None
        if self.labels is None:
            raise ValueError(
                f"--policy.type={self.config.type} was built without the training dataset's metadata, so "
                "it has no per-frame weights/targets: build it with make_policy(cfg, ds_meta=dataset.meta) "
                "(lerobot-train does this)"
            )
        return self.labels.gather(batch)


def weights_by_default(dataset_meta: Any, use_repaired_targets: bool) -> bool:
    """`use_weights` of `pacer` left unset: weight by `pacer.weight` unless the curation says not to.

    Raw targets always keep the weights. Repaired targets keep them unless the dataset's curation record
    (meta/pacer/curation.json) shows a repair that replaced distrusted labels outright, the default
    (:func:`pacer_curate.config.repaired_labels_need_weights`; `--preset paper` keeps the weights).
    """
    if not use_repaired_targets:
        return True
    record = Path(dataset_meta.root) / CURATION_PATH
    if not record.is_file():
        logging.info("pacer: no %s, so the loss is weighted by %s", record, WEIGHT)
        return True
    try:
        hyperparameters = CurationReport.read(dataset_meta.root).hyperparameters
        weighted = repaired_labels_need_weights(hyperparameters)
    except (ValueError, KeyError, TypeError, AttributeError) as err:
        raise ValueError(
            f"{record} has no readable 'hyperparameters' ({type(err).__name__}: {err}): re-run pacer-curate, "
            "or choose the loss weights with --policy.use_weights=true/false"
        ) from None
    logging.info(
        "pacer: %s (lambda_debias = %s in %s); pass --policy.use_weights=true/false to choose",
        f"loss weighted by {WEIGHT}" if weighted else f"unit weights on the repaired {TARGET}",
        hyperparameters.get("lambda_debias"),
        record,
    )
    return weighted


class PacerPolicy(WeightedMlpPolicy):
    """L = (1/B) sum_i w_i * Huber(f(x_i) - y*_i) (paper Sec. 3.5), y* normalised like the action."""

    config_class = PacerConfig
    name = "pacer"

    @property
    def needs_labels(self) -> bool:
        return self.config.use_weights is not False or self.config.use_repaired_targets

    @property
    def trains_on_repaired_targets(self) -> bool:
        return True

    def frame_labels(self, dataset_meta: Any, dataset_stats: Any) -> Labels:
        if self.config.use_weights is None:
            # Resolved once, on the training dataset, and kept in the config the checkpoint saves.
            self.config.use_weights = weights_by_default(dataset_meta, self.config.use_repaired_targets)
        columns = ([WEIGHT] if self.config.use_weights else []) + (
            [TARGET] if self.config.use_repaired_targets else []
        )
        if not columns:
            return None, None, None
        require_columns(dataset_meta, columns, f"--policy.type={self.config.type}")
        frames = read_frame_columns(dataset_meta, columns)
        weight = frames.get(WEIGHT)
        if weight is not None:
            weight = weight[:, 0]
            if not np.all(np.isfinite(weight)) or weight.min() < 0:
                raise ValueError(
                    f"{WEIGHT} of '{dataset_meta.repo_id}' has negative or non-finite values: "
                    "re-run pacer-curate"
                )
        target = frames.get(TARGET)
        if target is not None:
            if target.shape[1] != self.config.action_dim:
                raise ValueError(
                    f"{TARGET} has {target.shape[1]} dims but action has {self.config.action_dim}: "
                    "re-run pacer-curate on this dataset"
                )
            target = normalise_like_action(target, self.config, dataset_stats)
        return frames[INDEX], weight, target


class PacerBcPolicy(WeightedMlpPolicy):
    """L = (1/B) sum_i Huber(f(x_i) - a_i); works on any dataset with a vector state and an action."""

    config_class = PacerBcConfig
    name = "pacer_bc"


def demo_weights(
    episode_index: np.ndarray, corruption: np.ndarray, min_weight: float
) -> tuple[np.ndarray, dict[int, float]]:
    """Per-frame weight w_i = max(1 - m_i, min_weight), m_i = mean corruption of the frame's demo i.

    Returns the (N,) frame weights and the {episode: mass} map.
    """
    episodes, inverse = np.unique(episode_index, return_inverse=True)
    mass = np.bincount(inverse, weights=corruption) / np.bincount(inverse)
    weight = np.maximum(1.0 - mass, min_weight)
    return weight[inverse], {int(e): float(m) for e, m in zip(episodes, mass, strict=True)}


class PacerWbcPolicy(WeightedMlpPolicy):
    """L = (1/B) sum_i w_{demo(i)} * Huber(f(x_i) - a_i) (Weighted-BC, Appendix A.1)."""

    config_class = PacerWbcConfig
    name = "pacer_wbc"

    @property
    def needs_labels(self) -> bool:
        return True

    def corruption_column(self, dataset_meta: Any) -> str:
        """The column the corruption mass is computed from, per `corruption_source`."""
        source = self.config.corruption_source
        has_truth = CORRUPTED in dataset_meta.features
        has_trust = WEIGHT in dataset_meta.features
        if source == "ground_truth" or (source == "auto" and has_truth):
            if not has_truth:
                raise ValueError(
                    f"corruption_source=ground_truth but '{dataset_meta.repo_id}' has no {CORRUPTED} "
                    "column: use --policy.corruption_source=pacer on a pacer-curate output"
                )
            return CORRUPTED
        if not has_trust:
            raise ValueError(
                missing_columns_message(f"--policy.type={self.config.type}", dataset_meta.repo_id, [WEIGHT])
                + f" (or provide a {CORRUPTED} column)"
            )
        return WEIGHT

    def frame_labels(self, dataset_meta: Any, dataset_stats: Any) -> Labels:
        column = self.corruption_column(dataset_meta)
        frames = read_frame_columns(dataset_meta, [column])
        values = frames[column][:, 0]
        corruption = values if column == CORRUPTED else 1.0 - values
        weight, self.demo_mass = demo_weights(frames[EPISODE], corruption, self.config.min_demo_weight)
        return frames[INDEX], weight, None


# --- BC-RNN --------------------------------------------------------------------------------------------
class PacerBcrnnPolicy(PolicyConstruction, PreTrainedPolicy):
    """a_t = head(GRU(x_1..x_t)); trained on windows of `sequence_length` frames from a zero state."""

    config_class = PacerBcrnnConfig
    name = "pacer_bcrnn"

    def build_modules(self, config: PacerBcrnnConfig, dataset_meta: Any, dataset_stats: Any) -> None:
        self.gru = nn.GRU(
            config.state_dim, config.rnn_hidden_dim, num_layers=config.rnn_num_layers, batch_first=True
        )
        self.head = nn.Linear(config.rnn_hidden_dim, config.action_dim)
        self._hidden: Tensor | None = None

    def reset(self) -> None:
        """Clear the recurrent state (call at every episode start)."""
        self._hidden = None

    def _step(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        x = state_vector(batch, self.config.state_keys)
        if x.dim() == 2:
            x = x.unsqueeze(1)
        hidden = self._hidden
        if hidden is not None and hidden.shape[1] != x.shape[0]:
            hidden = None  # a new batch of environments: start from a fresh state
        out, hidden = self.gru(x, hidden)
        return self.head(out[:, -1]), hidden

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """(B, 1, d_a) next action from the carried hidden state, without advancing it."""
        self.eval()
        return self._step(batch)[0].unsqueeze(1)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """Next action; advances the hidden state kept across calls until `reset()`."""
        self.eval()
        action, self._hidden = self._step(batch)
        return action

    def forward(self, batch: dict[str, Tensor], reduction: str = "mean") -> tuple[Tensor, dict]:
        """MSE over the valid frames of each window; `reduction="none"` gives (B,) per-window losses."""
        x = state_vector(batch, self.config.state_keys)  # (B, L, d_x)
        target = batch[ACTION].float()  # (B, L, d_a)
        if x.dim() != 3:
            raise ValueError(
                f"pacer_bcrnn expects (batch, {self.config.sequence_length}, dim) state windows, got "
                f"{tuple(x.shape)}: train it with lerobot-train (which builds the windows)"
            )
        out, _ = self.gru(x)
        pred = self.head(out)
        valid = torch.ones(target.shape[:2], dtype=torch.bool, device=target.device)
        for key, value in batch.items():
            if key.endswith("_is_pad") and value.shape[:2] == valid.shape:
                valid &= ~value.bool()
        sq = ((pred - target) ** 2).mean(dim=-1) * valid
        per_sample = sq.sum(dim=1) / valid.sum(dim=1).clamp_min(1)
        return reduce_loss(per_sample, {"valid_frac": float(valid.float().mean())}, reduction)


# --- ILEED ---------------------------------------------------------------------------------------------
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


class PacerIleedPolicy(PolicyConstruction, PreTrainedPolicy):
    """Backbone -> {pi(s), mu(s), sigma(s)}; rho(s, i) = sigmoid(<f_phi(s), omega_i>) in [rho_min, 1]."""

    config_class = PacerIleedConfig
    name = "pacer_ileed"

    def build_modules(self, config: PacerIleedConfig, dataset_meta: Any, dataset_stats: Any) -> None:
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
            rho = self.expertise(state, batch[EPISODE].reshape(-1).long())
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
        return reduce_loss(per_sample, info, reduction)
