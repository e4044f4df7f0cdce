"""The interval abstraction layer as a torch module.

For a state ``s`` the layer outputs the ``2n`` values

    (L + k(s) g,  L + (k(s) + 1) g)          # all n lower bounds, then all n upper bounds

where ``k(s)`` is the grid's cell index (see :mod:`sarob_audit.core.grid`). The index is
computed in float64 against the grid's own edge array, so the layer and the certificates agree
on every float. The layer has no trainable parameters.

Its true gradient is zero almost everywhere. ``straight_through=True`` keeps the exact forward
value and passes the gradient of the identity backwards (BPDA), which gradient attacks and the
robust training surrogate need.
"""

from __future__ import annotations

import torch
from torch import nn

from sarob_audit.core.grid import Grid


class AbstractionLayer(nn.Module):
    """Snap states to grid cells and emit each cell's interval bounds."""

    def __init__(self, grid: Grid) -> None:
        super().__init__()
        self.grid = grid
        self.n_axes = len(grid.axis_edges)
        for i, e in enumerate(grid.axis_edges):
            self.register_buffer(
                f"edges_{i}", torch.as_tensor(e, dtype=torch.float64), persistent=False
            )

    def _edges(self, i: int) -> torch.Tensor:
        return getattr(self, f"edges_{i}")

    def cell_index(self, states: torch.Tensor) -> torch.Tensor:
        """``(B, n)`` (or ``(B, C, H, W)``) int64 cell indices; identical to
        :meth:`Grid.cell_index`. Index ``i`` along axis 1 (a dimension, or a channel) is
        searched in that axis's edges."""
        s = states.detach().to(torch.float64)  # (B, n) or (B, C, H, W)
        cols = []
        for i in range(self.n_axes):
            interior = self._edges(i)[1:-1].contiguous()
            cols.append(torch.searchsorted(interior, s[:, i].contiguous(), right=True))
        return torch.stack(cols, dim=1)

    def cell_features(self, idx: torch.Tensor) -> torch.Tensor:
        """Layer output of given cells: ``(B, 2n)`` float32, lowers then uppers
        (:meth:`Grid.features`, the one place the formula is written)."""
        return torch.from_numpy(self.grid.features(idx.detach().cpu().numpy()))

    def forward(self, states: torch.Tensor, straight_through: bool = False) -> torch.Tensor:
        feats = self.cell_features(self.cell_index(states))  # (B, 2n)
        if not straight_through:
            return feats
        x = states.to(torch.float32)
        x2 = torch.cat(
            [x, x], dim=1
        )  # (B, 2n) or (B, 2C, H, W), the identity the gradient flows through
        # Forward value is exactly `feats` (x2 - x2.detach() is 0.0); backward is identity.
        return feats + (x2 - x2.detach())
