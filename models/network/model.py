"""The PointNet-style pose network (paper §2.2, Figure 3), in torch.

A shared MLP (13 → 64 → 128 → 256, ReLU) applied to each of the 10 input rows, a max pool over
the rows → 256, then dense layers 1024 → 512 → 128 → 32 (ReLU) and a linear output (7 for the
``paper`` recipe). Permutation invariant by construction. ``masked_pool`` (our variant) leaves
the all-zero padding rows out of the max pool, so padding cannot act as a fake press.
Checkpoints carry ``ModelArgs`` so a model is rebuilt from the checkpoint alone.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import torch
from torch import nn


@dataclass
class ModelArgs:
    n_features: int = 13
    n_rows: int = 10
    shared: tuple[int, ...] = (64, 128, 256)
    head: tuple[int, ...] = (1024, 512, 128, 32)
    n_out: int = 7
    masked_pool: bool = False

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> "ModelArgs":
        d = dict(d)
        for k in ("shared", "head"):
            d[k] = tuple(d[k])
        return cls(**d)


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers)


class PoseNet(nn.Module):
    """(B, 10, 13) input → (B, n_out); see the module docstring for the layout."""

    def __init__(self, args: ModelArgs):
        super().__init__()
        self.args = args
        self.shared = _mlp([args.n_features, *args.shared])
        self.head = _mlp([args.shared[-1], *args.head])
        self.out = nn.Linear(args.head[-1], args.n_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        feat = self.shared(x)  # (B, 10, 256): the same MLP on every row
        if self.args.masked_pool:
            pad = (x.abs().sum(-1, keepdim=True) == 0)
            # Post-ReLU features are ≥ 0, so 0 is a neutral fill for the max over real rows.
            feat = feat.masked_fill(pad, 0.0)
        pooled = feat.max(dim=1).values
        return self.out(self.head(pooled))


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
