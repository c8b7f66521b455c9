"""`--policy.type=pacer_bcrnn`: the BC-RNN baseline (Appendix A.1): a GRU over short state sequences."""

from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig

from .configuration_base import PacerBaseConfig


@PreTrainedConfig.register_subclass("pacer_bcrnn")
@dataclass
class PacerBcrnnConfig(PacerBaseConfig):
    """GRU (hidden 128) over windows of `sequence_length` consecutive frames, MSE on the actions.

    lerobot-train draws every frame as the start of a window (frames t..t+L-1, padded frames past the
    episode end are masked out), i.e. stride 1: a superset of the paper's stride-16 windows (Table 3).
    Loss per window: mean squared error over its valid frames and the action dimensions (normalised
    units); the batch loss is the mean over windows. At inference the hidden state is carried across
    `select_action` calls and cleared by `reset()`.

    Args:
        rnn_hidden_dim: GRU hidden size.
        rnn_num_layers: stacked GRU layers.
        sequence_length: training window length L.
    """

    rnn_hidden_dim: int = 128
    rnn_num_layers: int = 1
    sequence_length: int = 32

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.sequence_length < 1 or self.rnn_hidden_dim < 1 or self.rnn_num_layers < 1:
            raise ValueError(
                "sequence_length, rnn_hidden_dim and rnn_num_layers must be >= 1 "
                f"(got {self.sequence_length}, {self.rnn_hidden_dim}, {self.rnn_num_layers})"
            )

    @property
    def observation_delta_indices(self) -> list[int]:
        return list(range(self.sequence_length))

    @property
    def action_delta_indices(self) -> list[int]:
        return list(range(self.sequence_length))
