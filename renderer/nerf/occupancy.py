"""Occupancy grid over the scene box (or, unbounded, the contracted cube around it: space.py): where the
field is known to be empty, no sample is taken.

A density estimate per cell is kept as a decaying maximum of the field's density
at a random point of the cell; a cell is occupied when one step through it would
be visibly opaque (sigma * step > threshold) or denser than the mean cell.
"""

from __future__ import annotations

import torch
from torch import Tensor

from . import space


class OccupancyGrid:
    def __init__(self, aabb: Tensor, res: int = 64, threshold: float = 0.01, decay: float = 0.95,
                 contract: bool = False):
        if contract and res % 4:
            raise ValueError(f"a contracted occupancy grid needs a multiple of 4 cells per side, not {res}")
        self.aabb = torch.as_tensor(aabb, dtype=torch.float32).reshape(2, 3)
        self.res, self.threshold, self.decay, self.contract = res, threshold, decay, contract
        self.density = torch.zeros(res**3)
        self.occupied = torch.ones(res**3, dtype=torch.bool)  # nothing is known empty before training

    def to(self, device) -> OccupancyGrid:
        self.aabb, self.density, self.occupied = (t.to(device) for t in (self.aabb, self.density, self.occupied))
        return self

    def cell_index(self, x: Tensor) -> Tensor:
        u = space.to_unit(x, self.aabb, self.contract)
        c = (u * self.res).long().clamp(0, self.res - 1)
        return (c[:, 0] * self.res + c[:, 1]) * self.res + c[:, 2]

    def query(self, x: Tensor) -> Tensor:
        """x [n, 3] -> occupied [n] (bool); outside the box counts as empty (nothing is, contracted)."""
        return self.occupied[self.cell_index(x)] & space.inside(x, self.aabb, self.contract)

    @torch.no_grad()
    def update(self, density_fn, step_size: float, fraction: float = 1.0, generator=None,
               chunk: int = 1 << 16) -> None:
        """Refresh `fraction` of the cells (random ones, plus all occupied ones when partial)."""
        n = self.res**3
        dev = self.density.device
        if fraction >= 1.0:
            cells = torch.arange(n, device=dev)
        else:
            pick = torch.randint(0, n, (int(n * fraction),), device=dev, generator=generator)
            cells = torch.unique(torch.cat([pick, self.occupied.nonzero()[:, 0]]))
        sigma = self._probe(density_fn, cells, self.res, generator, chunk)
        self.density[cells] = torch.maximum(self.density[cells] * self.decay, sigma)
        self.occupied = self.density > self.cutoff(step_size)

    def _probe(self, density_fn, cells: Tensor, res: int, generator, chunk: int) -> Tensor:
        """The density at one random point in each of `cells` (flat indices of a res^3 grid over this box)."""
        ijk = torch.stack([cells // (res * res), (cells // res) % res, cells % res], -1)
        u = (ijk + torch.rand(ijk.shape, device=cells.device, generator=generator)) / res
        x = space.from_unit(u, self.aabb, self.contract)
        return torch.cat([density_fn(x[i : i + chunk]).float() for i in range(0, len(x), chunk)])

    def cutoff(self, step_size: float) -> float:
        """The density over which a cell is occupied."""
        return min(self.threshold / step_size, self.density.mean().item())

    @torch.no_grad()
    def refined(self, density_fn, step_size: float, factor: int = 2, points: int = 4, generator=None,
                chunk: int = 1 << 16) -> OccupancyGrid:
        """A grid `factor` times finer per side to render with, baked once training ends: a fine cell inside an
        occupied cell is occupied when the densest of `points` random points in it is over this grid's cutoff.
        A trained surface is thinner than the training grid's cells (the room's rays take 4.6 steps through a
        64^3 cell), and training cannot afford the finer grid's refreshes."""
        res, dev = self.res * factor, self.density.device
        coarse = self.occupied.reshape(self.res, self.res, self.res)
        fine = coarse.repeat_interleave(factor, 0).repeat_interleave(factor, 1).repeat_interleave(factor, 2)
        cells = fine.reshape(-1).nonzero()[:, 0]
        densest = torch.zeros(len(cells), device=dev)
        for _ in range(points):
            densest = torch.maximum(densest, self._probe(density_fn, cells, res, generator, chunk))
        out = OccupancyGrid(self.aabb, res, self.threshold, self.decay, self.contract).to(dev)
        out.density[cells] = densest
        out.occupied = torch.zeros(res**3, dtype=torch.bool, device=dev)
        out.occupied[cells] = densest > self.cutoff(step_size)
        return out

    def state_dict(self) -> dict:
        return {"res": self.res, "threshold": self.threshold, "decay": self.decay, "contract": self.contract,
                "aabb": self.aabb.cpu(), "density": self.density.cpu(), "occupied": self.occupied.cpu()}

    @classmethod
    def from_state(cls, s: dict) -> OccupancyGrid:
        g = cls(s["aabb"], s["res"], s["threshold"], s["decay"], bool(s.get("contract", False)))
        g.density = s["density"].float()
        g.occupied = s["occupied"].bool()
        return g
