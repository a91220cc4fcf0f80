"""The planning belief: k pose hypotheses (p1 first) and the diagonal covariance A."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.se3 import FloatArray, Pose


@dataclass(frozen=True)
class PlanningBelief:
    """What the planner knows of the object: hypotheses and the belief's spread."""

    hypotheses: tuple[Pose, ...]
    """k >= 1 object poses in the world frame; ``hypotheses[0]`` is p1, the most likely one."""
    covariance_diagonal: FloatArray
    """(6,) variances of x, y, z [m²] and of the rotation about x, y, z [rad²] (the diagonal of A)."""
    stamp: float = 0.0
    """Time of the hypotheses message [s] (0 = unknown)."""
    weights: FloatArray | None = None
    """(k,) non-negative belief mass of each hypothesis (``/belief/hypothesis_weights``: the
    particle mass of each mode, a drawn top-up its particle's own weight); None = unknown
    (every hypothesis counts alike in the chance constraint)."""

    def __post_init__(self) -> None:
        if not self.hypotheses or not all(isinstance(p, Pose) for p in self.hypotheses):
            raise InvalidInputError("a planning belief needs at least one hypothesis Pose")
        if self.weights is not None:
            w = np.asarray(self.weights, dtype=np.float64).reshape(-1)
            if w.shape != (len(self.hypotheses),) or not np.all(np.isfinite(w)) or np.any(w < 0):
                raise InvalidInputError(f"hypothesis weights must be {len(self.hypotheses)} finite non-negative "
                                        f"values, got {w}")
            w.setflags(write=False)
            object.__setattr__(self, "weights", w)
        cov = np.asarray(self.covariance_diagonal, dtype=np.float64).reshape(-1)
        if cov.shape != (6,) or not np.all(np.isfinite(cov)) or np.any(cov < 0):
            raise InvalidInputError(f"covariance diagonal must be 6 finite non-negative values, got {cov}")
        cov.setflags(write=False)
        object.__setattr__(self, "hypotheses", tuple(self.hypotheses))
        object.__setattr__(self, "covariance_diagonal", cov)

    @property
    def p1(self) -> Pose:
        return self.hypotheses[0]

    def limited(self, k: int) -> PlanningBelief:
        """The belief with at most ``k`` hypotheses (p1 kept first)."""
        k = max(1, k)
        return PlanningBelief(self.hypotheses[:k], self.covariance_diagonal, self.stamp,
                              None if self.weights is None else self.weights[:k])

    def mass(self) -> FloatArray:
        """(k,) the hypotheses' weights normalised to sum 1 (equal when unknown or all zero)."""
        k = len(self.hypotheses)
        if self.weights is None or float(np.sum(self.weights)) <= 0.0:
            return np.full(k, 1.0 / k)
        return np.asarray(self.weights) / float(np.sum(self.weights))

    def reordered(self, first: int) -> PlanningBelief:
        """The belief with hypothesis ``first`` moved to the front (the rest keep their order)."""
        order = [first] + [i for i in range(len(self.hypotheses)) if i != first]
        return PlanningBelief(tuple(self.hypotheses[i] for i in order), self.covariance_diagonal, self.stamp,
                              None if self.weights is None else self.weights[order])

    def matrices(self) -> FloatArray:
        """(k, 4, 4) hypothesis poses as matrices (computed once per belief: a fresh copy each call)."""
        cached = self.__dict__.get("_matrices")
        if cached is None:
            cached = np.array([p.matrix() for p in self.hypotheses])
            cached.setflags(write=False)
            object.__setattr__(self, "_matrices", cached)
        return cached.copy()

    @classmethod
    def point(cls, pose: Pose) -> PlanningBelief:
        """A belief that is certain of ``pose``."""
        return cls((pose,), np.zeros(6))


def covariance_from_hypotheses(hypotheses: tuple[Pose, ...] | list[Pose]) -> FloatArray:
    """Diagonal (6,) of the hypotheses' spread about p1 (positions [m²], rotation vectors [rad²]).

    The paper's A ("the diagonal covariance matrix of our sampled states"); the planner uses it
    when no belief estimate has arrived.
    """
    if not hypotheses:
        raise InvalidInputError("no hypotheses")
    p1 = hypotheses[0]
    positions = np.array([p.position for p in hypotheses])
    rotations = np.array([(p.rotation * p1.rotation.inv()).as_rotvec() for p in hypotheses])
    if len(hypotheses) < 2:
        return np.zeros(6)
    return np.concatenate([np.var(positions, axis=0), np.mean(rotations ** 2, axis=0)])
