"""The seeded trial generator (DESIGN.md §5): where the object stands and how wrong the camera is.

A trial is a true object pose on the table, a depth-noise level, and the camera extrinsic
that perception *believes* (the true mount perturbed). A point ``x`` seen by the camera is
placed by perception at ``R_δ (x − c) + c + t`` (camera centre ``c``, believed rotation
``R_δ`` about it, believed shift ``t``), so the object's estimate is off by
``(R_δ − I)(x − c) + t``. The generator draws ``R_δ`` (a small rotation about a random axis)
and the direction of ``t``, then scales ``t`` so that this induced error at the true object
position has the drawn magnitude: the initial belief errs by 4–7 cm and a few degrees, the
regime of the paper's Table I.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from regrasp_common.core.errors import InvalidInputError
from regrasp_common.core.se3 import FloatArray, Pose


@dataclass(frozen=True, kw_only=True)
class TrialConfig:
    """Ranges the generator draws from (uniformly) [m, rad]."""

    regime: str = "miscalibrated"
    """Name of the regime these ranges describe (recorded with every trial; see ``REGIMES``)."""
    object_name: str = "mug"
    x_range: tuple[float, float] = (0.55, 0.65)
    y_range: tuple[float, float] = (-0.08, 0.08)
    yaw_range: tuple[float, float] = (-math.pi, math.pi)
    depth_noise_std: float = 0.001
    """[m]"""
    induced_error_range: tuple[float, float] = (0.04, 0.07)
    """Magnitude of the object-position error the miscalibration causes [m]."""
    camera_rotation_range_deg: tuple[float, float] = (0.5, 2.0)
    """Angle of the believed camera rotation about its centre [deg]."""
    horizontal_shift: bool = True
    """Shift the believed camera only horizontally (the table height is then still right)."""

    def __post_init__(self) -> None:
        for name in ("x_range", "y_range", "yaw_range", "induced_error_range", "camera_rotation_range_deg"):
            low, high = getattr(self, name)
            if not (math.isfinite(low) and math.isfinite(high) and low <= high):
                raise InvalidInputError(f"{name} must be a finite (low, high) with low <= high, got {(low, high)}")
        if self.depth_noise_std < 0.0 or self.induced_error_range[0] < 0.0:
            raise InvalidInputError("depth_noise_std and induced errors must be >= 0")


@dataclass(frozen=True)
class Occluder:
    """A static box in the scene: centre pose in world and full extents [m]."""

    pose: Pose
    size: tuple[float, float, float]


@dataclass(frozen=True)
class TrialSpec:
    """One trial: the truth for the sim, the belief-side miscalibration for perception."""

    trial: int
    seed: int
    object_name: str
    object_xy: tuple[float, float]
    object_yaw: float
    """[rad]"""
    depth_noise_std: float
    """[m]"""
    camera_believed: Pose
    """Optical-frame pose in world that perception is told (the true mount, perturbed)."""
    camera_shift: tuple[float, float, float]
    """Believed minus true camera centre [m]."""
    camera_rotation_deg: float
    """Angle of the believed rotation about the camera centre [deg]."""
    induced_error: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0))
    """Object-position error the miscalibration alone causes [m] (before fitting error)."""
    regime: str = "miscalibrated"
    """The regime the trial was drawn from."""
    occluders: tuple[Occluder, ...] = ()
    """Static boxes placed for this trial (SetupTrial.occluder_poses / occluder_sizes)."""
    depth_dropout: float = 0.0
    """Fraction of depth pixels lost (SetupTrial.depth_dropout)."""

    def object_pose(self, rest_z: float) -> Pose:
        half = 0.5 * self.object_yaw
        return Pose(np.array([self.object_xy[0], self.object_xy[1], rest_z]),
                    np.array([0.0, 0.0, math.sin(half), math.cos(half)]))

    def params(self) -> dict[str, object]:
        """Flat description for records (JSON-friendly)."""
        out = asdict(self)
        out.pop("camera_believed")
        out["occluders"] = [{"position": o.pose.position.tolist(), "quaternion_xyzw": o.pose.quaternion.tolist(),
                             "size": list(o.size)} for o in self.occluders]
        out["camera_believed_xyz"] = self.camera_believed.position.tolist()
        out["camera_believed_quat_xyzw"] = self.camera_believed.quaternion.tolist()
        out["induced_error_m"] = float(np.linalg.norm(self.induced_error))
        return out


REGIMES: tuple[str, ...] = ("miscalibrated",)
"""Known regimes; ``regime_config`` gives each one's generator ranges."""
DEFAULT_REGIME = "miscalibrated"


def regime_config(name: str, *, object_name: str = "mug") -> TrialConfig:
    """The generator ranges of regime ``name`` for ``object_name``.

    ``miscalibrated``: a clean cloud and a camera extrinsic error that biases every fit by
    4-7 cm (one cluster, off the truth).
    """
    if name == "miscalibrated":
        return TrialConfig(regime=name, object_name=object_name)
    raise InvalidInputError(f"unknown trial regime {name!r}; known: {', '.join(REGIMES)}")


def trial_seed(study_seed: int, trial: int) -> int:
    """Seed of trial ``trial`` of a study: distinct, stable, and independent of the strategy
    (paired trials share it)."""
    return int(np.random.SeedSequence([study_seed, trial]).generate_state(1)[0])


def belief_seed(seed: int) -> int:
    """Seed a trial gives the belief (InitBelief.seed): derived from the trial's seed, never 0
    (0 asks the node to continue its own stream)."""
    return int(np.random.SeedSequence([seed, 1]).generate_state(1)[0]) or 1


def generate_trial(trial: int, seed: int, camera_true: Pose, config: TrialConfig | None = None) -> TrialSpec:
    """Draw trial ``trial`` from ``seed`` (same seed → same trial)."""
    config = config or TrialConfig()
    rng = np.random.default_rng(seed)
    x = float(rng.uniform(*config.x_range))
    y = float(rng.uniform(*config.y_range))
    yaw = float(rng.uniform(*config.yaw_range))
    target = np.array([x, y, 0.05])
    angle = math.radians(float(rng.uniform(*config.camera_rotation_range_deg)))
    axis = _unit(rng.normal(size=3))
    rotation = Rotation.from_rotvec(angle * axis)
    c = camera_true.position
    from_rotation = rotation.apply(target - c) - (target - c)
    direction = rng.normal(size=3)
    if config.horizontal_shift:
        direction[2] = 0.0
    direction = _unit(direction)
    magnitude = float(rng.uniform(*config.induced_error_range))
    shift = _shift_for_error(from_rotation, direction, magnitude)
    believed = Pose(c + shift, (rotation * Rotation.from_quat(camera_true.quaternion.copy())).as_quat())
    return TrialSpec(trial=trial, seed=seed, regime=config.regime, object_name=config.object_name, object_xy=(x, y), object_yaw=yaw,
                     depth_noise_std=config.depth_noise_std, camera_believed=believed,
                     camera_shift=tuple(float(v) for v in shift),  # type: ignore[arg-type]
                     camera_rotation_deg=math.degrees(angle),
                     induced_error=tuple(float(v) for v in from_rotation + shift))  # type: ignore[arg-type]


def _shift_for_error(from_rotation: FloatArray, direction: FloatArray, magnitude: float) -> FloatArray:
    """``s·direction`` with s ≥ 0 such that ``|from_rotation + s·direction| = magnitude``.

    If the rotation alone already errs by more than ``magnitude``, no shift is added.
    """
    along = float(from_rotation @ direction)
    discriminant = along * along - float(from_rotation @ from_rotation) + magnitude * magnitude
    if discriminant < 0.0:
        return np.zeros(3)
    return max(0.0, -along + math.sqrt(discriminant)) * direction


def _unit(v: FloatArray) -> FloatArray:
    norm = float(np.linalg.norm(v))
    return v / norm if norm > 1e-12 else np.array([1.0, 0.0, 0.0])
