"""BC-RNN baseline (Appendix A.1): GRU over state sequences, MSE on the actions."""

import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION
from torch import Tensor, nn

from .configuration_pacer_bcrnn import PacerBcrnnConfig
from .curated import reject_replaced_action
from .networks import state_vector


class PacerBcrnnPolicy(PreTrainedPolicy):
    """a_t = head(GRU(x_1..x_t)); trained on windows of `sequence_length` frames from a zero state."""

    config_class = PacerBcrnnConfig
    name = "pacer_bcrnn"

    def __init__(self, config: PacerBcrnnConfig, dataset_meta=None, **kwargs):
        super().__init__(config)
        config.validate_features()
        reject_replaced_action(dataset_meta, config.type)
        self.config = config
        self.gru = nn.GRU(
            config.state_dim, config.rnn_hidden_dim, num_layers=config.rnn_num_layers, batch_first=True
        )
        self.head = nn.Linear(config.rnn_hidden_dim, config.action_dim)
        self._hidden: Tensor | None = None

    def get_optim_params(self) -> dict:
        return self.parameters()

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
        info = {"valid_frac": float(valid.float().mean())}
        if reduction == "none":
            return per_sample, info
        if reduction != "mean":
            raise ValueError(f"unknown reduction '{reduction}': use 'mean' or 'none'")
        return per_sample.mean(), info
