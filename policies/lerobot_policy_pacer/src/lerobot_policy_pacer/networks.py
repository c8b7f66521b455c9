"""Small building blocks shared by the policies: the MLP and the state-vector assembly."""

import torch
from torch import Tensor, nn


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
