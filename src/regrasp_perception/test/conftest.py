"""Fixtures of the perception tests: object templates and sim-rendered clouds (no ROS)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from regrasp_common.core.object_model import ObjectModel, load_object
from regrasp_common.core.robot_model import RobotModel
from regrasp_common.core.se3 import Pose
from regrasp_perception.core.model import ModelConfig, ObjectTemplate, build_template
from regrasp_sim.core.world import HandSim

Render = Callable[[str, Pose, float], np.ndarray]


@pytest.fixture(scope="session")
def perception_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A cache dir of this test session (pair tables built here, never the user's)."""
    return tmp_path_factory.mktemp("perception_cache")


@pytest.fixture(scope="session")
def objects() -> dict[str, ObjectModel]:
    return {name: load_object(name) for name in ("mug", "box", "cylinder")}


@pytest.fixture(scope="session")
def templates(objects: dict[str, ObjectModel], perception_cache: Path) -> dict[str, ObjectTemplate]:
    return {name: build_template(obj, config=ModelConfig(), cache_dir=perception_cache)
            for name, obj in objects.items()}


@pytest.fixture(scope="session")
def render(robot: RobotModel, objects: dict[str, ObjectModel]) -> Iterator[Render]:
    """``render(name, true_pose, depth_noise_std)`` -> cloud (N, 3) in the optical frame, as the sim publishes it."""
    sims: dict[str, HandSim] = {}

    def _render(name: str, pose: Pose, noise: float) -> np.ndarray:
        if name not in sims:
            sims[name] = HandSim(robot, objects[name], rng=np.random.default_rng(3))
        sim = sims[name]
        sim.depth_noise_std = noise
        sim.place_object(pose)
        return np.asarray(sim.depth_points(sim.render_depth()), dtype=np.float64)

    yield _render
    for sim in sims.values():
        sim.close()

