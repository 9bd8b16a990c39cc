"""TANet's triple attention (TA) on the points of each pillar (Liu et al., AAAI 2020, Sec. 3.1).

Shapes: ``P`` pillars, ``T`` point slots (``max_points_per_pillar``; the point-wise and voxel-wise FCs act
along it, as in the paper), ``N`` real points, ``C`` channels; ``means`` ``(P, 3)`` is each pillar's mean point
xyz. Inside the stack the points are packed, ``(N, C)`` with a :class:`models.tanet.pillar_net.PointIndex`, so
padded slots are never read (see :mod:`models.tanet.pillar_net`); :class:`StackedTripleAttention` takes the
padded ``(P, T, C)`` layout and packs it.
"""
from __future__ import annotations

from typing import Tuple

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from .pillar_net import PFNLayer, PointIndex

__all__ = [
    "PointWiseAttention",
    "ChannelWiseAttention",
    "PointChannelAttention",
    "VoxelWiseAttention",
    "TripleAttention",
    "StackedTripleAttention",
]


def _squeeze_fc(dim: int, reduction: int) -> nn.Sequential:
    """``dim -> max(dim // r, 1) -> dim`` FC with a ReLU in between (the attention excitation MLP)."""
    h = max(1, dim // reduction)
    return nn.Sequential(nn.Linear(dim, h), nn.ReLU(inplace=True), nn.Linear(h, dim))


class PointWiseAttention(nn.Module):
    """Point-wise attention: max over channels -> FC (T -> T/r -> T) -> one logit per point.

    ``(N, C)`` -> ``(N,)`` (pre-sigmoid; combined with the channel logits). Padded slots enter the FC as 0.
    """

    def __init__(self, num_points: int, reduction: int) -> None:
        super().__init__()
        self.fc = _squeeze_fc(num_points, reduction)

    def forward(self, x: Tensor, index: PointIndex) -> Tensor:
        """``x`` ``(N, C)`` -> ``(N,)``."""
        return index.gather(self.fc(index.to_dense(x.amax(dim=1))))


class ChannelWiseAttention(nn.Module):
    """Channel-wise attention: max over the pillar's points -> FC (C -> C/r -> C) -> one logit per channel.

    ``(N, C)`` -> ``(P, C)`` (pre-sigmoid).
    """

    def __init__(self, channels: int, reduction: int) -> None:
        super().__init__()
        self.fc = _squeeze_fc(channels, reduction)

    def forward(self, x: Tensor, index: PointIndex) -> Tensor:
        """``x`` ``(N, C)`` -> ``(P, C)``."""
        return self.fc(index.pillar_max(x))


class PointChannelAttention(nn.Module):
    """Combined point-channel attention: ``W = sigmoid(point_logit (T, 1) * channel_logit (1, C))`` per pillar.

    ``(N, C)`` -> ``(x * W, W)``, both ``(N, C)``.
    """

    def __init__(self, channels: int, num_points: int, reduction: int) -> None:
        super().__init__()
        self.point = PointWiseAttention(num_points, reduction)
        self.channel = ChannelWiseAttention(channels, reduction)

    def forward(self, x: Tensor, index: PointIndex) -> Tuple[Tensor, Tensor]:
        """``x`` ``(N, C)`` -> ``((N, C), (N, C))``."""
        w = torch.sigmoid(self.point(x, index).unsqueeze(1) * self.channel(x, index)[index.pillar])
        return x * w, w


class VoxelWiseAttention(nn.Module):
    """Voxel-wise attention: one weight per pillar from its points' features and the pillar's mean point.

    Each real point's features are concatenated with the pillar mean xyz and mapped by FC (C + 3 -> 1) + ReLU;
    the ``T`` per-slot values (0 in padded slots) by FC (T -> 1) to one logit; the weight is its sigmoid.
    ``(N, C)``, means ``(P, 3)`` -> ``(P, 1)`` in (0, 1).

    (The paper's code puts a ReLU after the second FC as well, which confines the weight to [0.5, 1); here the
    logit goes straight into the sigmoid.)
    """

    def __init__(self, channels: int, num_points: int) -> None:
        super().__init__()
        self.channels = channels
        self.point_fc = nn.Linear(channels + 3, 1)
        self.pillar_fc = nn.Linear(num_points, 1)

    def forward(self, x: Tensor, index: PointIndex, means: Tensor) -> Tensor:
        """``x`` ``(N, C)``, ``means`` ``(P, 3)`` -> ``(P, 1)``."""
        # FC([x, mean]) = x W_x + (mean W_m + b): the mean part once per pillar, no (N, C + 3) concatenation.
        w, c = self.point_fc.weight, self.channels
        per_pillar = F.linear(means, w[:, c:], self.point_fc.bias)  # (P, 1)
        per_point = F.relu(F.linear(x, w[:, :c]) + per_pillar[index.pillar])[:, 0]  # squeeze(1) exports an If
        return torch.sigmoid(self.pillar_fc(index.to_dense(per_point)))


class TripleAttention(nn.Module):
    """One TA module: point-channel attention, voxel-wise attention, then feature boosting.

    ``F' = V * (x * W)`` with ``W`` the point-channel and ``V`` the voxel-wise weights; boosting is
    ``ReLU(FC([F', x]))`` (``boost="concat"``, lifts ``in_channels`` to ``out_channels``: the first TA of the
    stack) or ``ReLU(FC(x + F'))`` (``boost="add"``, needs ``in_channels == out_channels``: the second).
    ``(N, C_in)``, means ``(P, 3)`` -> ``(N, C_out)``.
    """

    def __init__(self, in_channels: int, out_channels: int, num_points: int, reduction: int, boost: str) -> None:
        super().__init__()
        if boost not in ("concat", "add"):
            raise ValueError(f"boost={boost!r}: expected 'concat' or 'add'")
        if boost == "add" and in_channels != out_channels:
            raise ValueError(f"boost='add' needs in_channels == out_channels, got {in_channels} != {out_channels}")
        self.boost = boost
        self.point_channel = PointChannelAttention(in_channels, num_points, reduction)
        self.voxel = VoxelWiseAttention(in_channels, num_points)
        self.fc = nn.Linear(2 * in_channels if boost == "concat" else in_channels, out_channels)

    def forward(self, x: Tensor, index: PointIndex, means: Tensor) -> Tensor:
        """``x`` ``(N, C_in)``, ``means`` ``(P, 3)`` -> ``(N, C_out)``."""
        attended, _ = self.point_channel(x, index)
        attended = self.voxel(attended, index, means)[index.pillar] * attended
        boosted = torch.cat([attended, x], dim=1) if self.boost == "concat" else x + attended
        return F.relu(self.fc(boosted))


class StackedTripleAttention(nn.Module):
    """TANet's pillar feature net: two stacked TA modules, then the PFN layer.

    TA 1 lifts the decorated input (10-d: x, y, z, r, offsets to the pillar mean and centre) to
    ``boost_channels`` by concatenation boosting; TA 2 works on ``boost_channels`` with additive boosting; the
    PFN layer (linear + BN + ReLU, max over the real points) gives one ``out_channels`` feature per pillar.
    ``features`` ``(P, T, C_in)``, ``mask`` ``(P, T)`` bool, ``means`` ``(P, 3)`` -> ``(P, C_out)``; the content of
    padded slots is never read, and a pillar without real points gives 0.
    """

    def __init__(self, in_channels: int, boost_channels: int, out_channels: int, num_points: int, reduction: int,
                 bn_eps: float, bn_momentum: float) -> None:
        super().__init__()
        self.ta1 = TripleAttention(in_channels, boost_channels, num_points, reduction, boost="concat")
        self.ta2 = TripleAttention(boost_channels, boost_channels, num_points, reduction, boost="add")
        self.pfn = PFNLayer(boost_channels, out_channels, bn_eps, bn_momentum)

    def forward(self, features: Tensor, mask: Tensor, means: Tensor) -> Tensor:
        """``(P, T, C_in)``, ``(P, T)``, ``(P, 3)`` -> ``(P, C_out)``."""
        index = PointIndex(mask)
        x = index.gather(features)
        x = self.ta1(x, index, means)
        x = self.ta2(x, index, means)
        return self.pfn(x, index)
