"""Fixtures: one headless world per module (DIRECT client, closed on teardown)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from regrasp_common.core.object_model import load_object
from regrasp_common.core.robot_model import RobotModel
from regrasp_sim.core.world import HandSim

MUG_POSE_XY = (0.6, 0.05)


@pytest.fixture(scope="module")
def world(robot: RobotModel) -> Iterator[HandSim]:
    sim = HandSim(robot, load_object("mug"), rng=np.random.default_rng(3))
    yield sim
    sim.close()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
