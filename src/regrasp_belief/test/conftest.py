"""Fixtures of the belief tests: robot, mug, hand geometry, one headless sim world."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from regrasp_belief.core.likelihood import HandGeometry
from regrasp_common.core.kinematics import Kinematics
from regrasp_common.core.object_model import ObjectModel
from regrasp_common.core.robot_model import RobotModel


@pytest.fixture(scope="session")
def geometry(robot: RobotModel, kinematics: Kinematics) -> HandGeometry:
    return HandGeometry.build(robot, kinematics)


@pytest.fixture(scope="module")
def world(robot: RobotModel, mug: ObjectModel) -> Iterator[object]:
    from regrasp_sim.core.world import HandSim

    sim = HandSim(robot, mug, rng=np.random.default_rng(3))
    yield sim
    sim.close()
