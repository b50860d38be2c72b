"""Glowworm Swarm Optimization for multiple sources (Krishnanand & Ghose) as an ask/tell engine.

The peer algorithm of issue 6, written from the papers' equations, behind ClassicalCSA's public
surface so that it runs in the same loop, on the same scenarios, seeds and stop rules:

- luciferin: ``l_i <- (1 - rho) l_i + gamma J(x_i)`` with J the reading at the robot's actual
  position (done in ``tell``);
- neighbours: ``N_i = {j : d_ij < r_d,i and l_i < l_j}`` among the active robots;
- movement: neighbour j chosen with probability ``(l_j - l_i) / sum_k (l_k - l_i)``, then a step
  ``s`` toward it; a glowworm without a brighter neighbour stays where it is;
- decision range: ``r_d,i <- min(r_s, max(0, r_d,i + beta (n_t - |N_i|)))``.

GSO has no notion of a declared source, so this engine declares what the swarm shows at each
moment: groups of at least N-hat glowworms inside a b x b square (``territory.find_groups``),
each centred at its brightest member, kept only if that member reads gas, merged when their
squares overlap (``territory.merge_territory``). The declarations are a snapshot of the current
positions, not a memory: a cluster that leaves a source takes its declaration with it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from planner.engine.cuckoo import ClassicalCSA
from planner.engine.geometry import FloatArray
from planner.engine.territory import Territory, find_groups, merge_territory


def luciferin_update(luciferin: FloatArray, readings: FloatArray, rho: float, gamma: float) -> FloatArray:
    """l <- (1 - rho) l + gamma J."""
    return (1.0 - rho) * luciferin + gamma * readings


def decision_range_update(
    ranges: FloatArray, neighbours: NDArray[np.intp], beta: float, n_t: int, sensing_range: float
) -> FloatArray:
    """r_d <- min(r_s, max(0, r_d + beta (n_t - |N|)))."""
    return np.minimum(sensing_range, np.maximum(0.0, ranges + beta * (n_t - neighbours)))


def gso_moves(
    positions: FloatArray,
    luciferin: FloatArray,
    ranges: FloatArray,
    step: float,
    uniforms: FloatArray,
) -> tuple[FloatArray, NDArray[np.intp]]:
    """One movement phase: new positions and each glowworm's neighbour count |N_i|.

    ``uniforms`` holds one U[0, 1) draw per glowworm (drawn whether or not it has neighbours, so
    the number of draws never depends on the data) for the roulette choice of the neighbour.
    """
    offset = positions[None, :, :] - positions[:, None, :]
    squared = (offset**2).sum(axis=-1)
    brighter = luciferin[None, :] > luciferin[:, None]
    neighbours = brighter & (squared < (ranges**2)[:, None])
    counts = neighbours.sum(axis=1)
    weights = np.where(neighbours, luciferin[None, :] - luciferin[:, None], 0.0)
    cumulative = np.cumsum(weights, axis=1)
    total = cumulative[:, -1] if len(positions) else np.empty(0)
    moving = counts > 0
    chosen = np.argmax(cumulative > (uniforms * total)[:, None], axis=1)
    rows = np.arange(len(positions))
    towards = offset[rows, chosen]
    length = np.sqrt(squared[rows, chosen])
    safe = moving & (length > 0)
    moves = np.zeros_like(positions)
    moves[safe] = step * towards[safe] / length[safe, None]
    return positions + moves, counts


class GlowwormSwarm(ClassicalCSA):
    """GSO: every robot is a glowworm that moves a step toward a brighter neighbour each generation.

    Subclasses ClassicalCSA for the bookkeeping of the ask/tell interface (robot ids, active mask,
    the deployment, serialisation); the nests hold each glowworm's current sample (GSO keeps no
    memory of past samples), so ``best`` is the brightest reading where a glowworm is now.
    """

    def _init_extension(self) -> None:
        g = self.config.gso
        n = len(self.robot_ids)
        self.luciferin = np.full(n, g.l0, dtype=float)
        self.decision_range = np.full(n, g.initial_range, dtype=float)
        self._declared: tuple[int, list[Territory]] | None = None

    # -- the ask/tell interface ---------------------------------------------------------------

    def _update_nests(self, idx: NDArray[np.intp], pos: FloatArray, values: FloatArray) -> None:
        """No P_a (GSO has no nests): the "nest" is where the glowworm is; then the luciferin update."""
        self.nest_positions[idx] = pos
        self.nest_fitness[idx] = values
        g = self.config.gso
        self.luciferin[idx] = luciferin_update(self.luciferin[idx], values, g.rho, g.gamma)

    def _eligible_nests(self) -> NDArray[np.bool_]:
        return np.isfinite(self.nest_fitness) & self.active

    def _propose(self, idx: NDArray[np.intp]) -> FloatArray:
        """Movement phase, then the decision-range update, over the active glowworms."""
        g = self.config.gso
        uniforms = self.rng.random(len(idx))
        targets, counts = gso_moves(
            self.positions[idx], self.luciferin[idx], self.decision_range[idx], g.step, uniforms
        )
        self.decision_range[idx] = decision_range_update(
            self.decision_range[idx], counts, g.beta, g.n_t, g.sensing_range
        )
        return self.area.clip(targets)

    # -- declared sources -------------------------------------------------------------------

    @property
    def territories(self) -> list[Territory]:
        """The clusters the swarm shows now, as territories (recomputed when the state changes)."""
        if self._declared is None or self._declared[0] != self._version:
            self._declared = (self._version, self._clusters())
        return self._declared[1]

    @property
    def declared_sources(self) -> FloatArray:
        return np.array([t.source for t in self.territories], dtype=float).reshape(-1, 2)

    def _clusters(self) -> list[Territory]:
        cfg = self.config
        idx = np.flatnonzero(self.active & np.isfinite(self.readings))
        groups = find_groups(self.positions[idx], self.readings[idx], cfg.n_hat, cfg.territory_side)
        territories: list[Territory] = []
        for members in groups:
            local = idx[members]
            best = local[np.argmax(self.readings[local])]
            reading = float(self.readings[best])
            if cfg.declare_requires_gas and reading < cfg.gas_threshold:
                continue
            square = (float(self.positions[best, 0]), float(self.positions[best, 1]))
            new = Territory(squares=(square,), readings=(reading,), generation=self.generation)
            territories = merge_territory(territories, new, cfg.territory_side)
        return territories

    # -- serialisation ----------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        data = super().to_dict()
        data["luciferin"] = self.luciferin.tolist()
        data["decision_range"] = self.decision_range.tolist()
        return data

    def _load(self, data: dict[str, Any]) -> None:
        super()._load(data)
        self.luciferin = np.array(data["luciferin"], dtype=float)
        self.decision_range = np.array(data["decision_range"], dtype=float)
        self._declared = None
