"""The model (what stays constant in a run) and the state (what a step changes).

After :mod:`monge.solvers.base`: both are frozen.  The state carries, besides the monopoles
(docs/theory.md §6.2: positions, Burgers vectors, line elements) and the transport stencil of
their configuration, the running totals of what the steps did (remeshing, substeps, minimiser
iterations, cross-slips) and the energy after every step, which ``summary.json`` reports.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import NamedTuple

import numpy as np

from monge.case.dislocations import DislocationCase
from monge.core.lines import LineStencil
from monge.solvers.dislocations.elasticity import DEFAULT_KERNEL, ElasticParams, PairKernel

__all__ = ["EnergyRecord", "Model", "State", "Totals", "interacting"]


@dataclass(frozen=True)
class Model:
    """What stays constant in a run: the case, the elastic constants, the applied stress, the
    pair kernel, the Burgers content at t = 0 and the initial lines (for the plot)."""

    case: DislocationCase
    params: ElasticParams
    sigma: np.ndarray  # (3, 3) applied stress
    content0: np.ndarray  # (3, 3) sum_a b_a (x) xi_a at t = 0
    initial: tuple  # (x, xi, line) at t = 0
    kernel: PairKernel = DEFAULT_KERNEL


@dataclass(frozen=True)
class Totals:
    """What the steps have done so far (reported by ``diagnostics``, in this order)."""

    splits: int = 0
    merges: int = 0
    removed: int = 0
    removed_content: float = 0.0  # |sum b (x) xi| of the monopoles removed with their loops
    substeps: int = 0
    iterations: int = 0  # of the minimiser
    cross_slips: int = 0
    stencil_fallbacks: int = 0  # stencils that fell back to the Gaussian
    respaced: int = 0
    respace_energy_change: float = 0.0  # the largest relative energy jump at a re-spacing
    annihilations: int = 0  # pairs of opposite monopoles reconnected (transport.reconnect)
    junctions: int = 0  # line-free: junction monopoles formed (Frank's rule)
    absorbed: int = 0  # loops absorbed by the sink ([sink])
    absorbed_monopoles: int = 0  # their monopoles
    absorbed_work: float = 0.0  # the applied work W of the absorbed loops when they went

    def add(self, **counts) -> Totals:
        """These totals with ``counts`` added."""
        return replace(self, **{k: getattr(self, k) + v for k, v in counts.items()})

    def respace_change(self, change: float) -> Totals:
        """These totals with ``respace_energy_change`` raised to ``change`` if larger."""
        return replace(self, respace_energy_change=max(self.respace_energy_change, change))

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


class EnergyRecord(NamedTuple):
    """The energies after one step (or at t = 0)."""

    step: int
    time: float
    energy: float  # E = elastic + core
    elastic_energy: float
    potential: float  # E - W


@dataclass(frozen=True)
class State:
    t: float
    step: int
    x: np.ndarray  # (M, 3) positions
    b: np.ndarray  # (M, 3) Burgers vectors (never changed)
    xi: np.ndarray  # (M, 3) line elements
    normals: np.ndarray  # (M, 3) glide-plane normals
    pinned: np.ndarray  # (M,) bool
    line: np.ndarray  # (M,) int, the loop each monopole came from
    node: np.ndarray  # (M,) bool, the monopoles that carry the transport map
    velocity: np.ndarray  # (M, 3) dx/dt of the last step
    stencil: LineStencil  # the transport operator of this configuration
    elastic: float  # elastic (pair-sum) energy
    core: float  # core energy
    work: float  # applied work W
    totals: Totals = Totals()
    energy_history: tuple[EnergyRecord, ...] = ()  # at t = 0 and after every step
    # (M,) bool: pinned monopoles that only close the current (the "inert" arms of a
    # Frank-Read source) and take no part in the elastic energy; None: none
    inert: np.ndarray | None = None

    def __post_init__(self):
        if self.inert is None:
            object.__setattr__(self, "inert", np.zeros(self.x.shape[0], bool))

    @property
    def interacting(self) -> np.ndarray | None:
        """The monopoles of the elastic energy (a mask), or None when they all are."""
        return interacting(self.inert)

    @property
    def energy(self) -> float:
        """The energy E = elastic + core."""
        return self.elastic + self.core

    @property
    def points(self) -> np.ndarray:
        return self.x

    @property
    def nodes(self) -> np.ndarray:
        """Positions of the transport nodes (a subset of the monopoles)."""
        return self.x[self.node]


def interacting(inert: np.ndarray) -> np.ndarray | None:
    """The mask of the monopoles that take part in the elastic energy (None: all of them)."""
    return ~inert if inert.any() else None
