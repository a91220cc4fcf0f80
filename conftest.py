"""Every test run gets loopback-only DDS and a ROS domain of its own.

The domain is held through domain_coordinator (as launch_testing does), so parallel
runs on one machine never share a domain. A node tested in-process alone
(``regrasp_common.testing.InProcessGraph``) gets a domain of its own on top of that.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from regrasp_common.core.kinematics import Kinematics
from regrasp_common.core.object_model import ObjectModel, load_object
from regrasp_common.core.robot_model import RobotModel, build_robot_model
from regrasp_common.ros_env import DOMAIN_VAR, clean_stale_shared_memory, ensure_loopback

ensure_loopback()


@pytest.fixture(scope="session")
def robot() -> RobotModel:
    """The generated 21-DoF arm+hand (shared by every package's tests)."""
    return build_robot_model()


@pytest.fixture(scope="session")
def kinematics(robot: RobotModel) -> Kinematics:
    return Kinematics(robot)


@pytest.fixture(scope="session")
def mug() -> ObjectModel:
    return load_object("mug")


@pytest.fixture(scope="session", autouse=True)
def ros_domain() -> Iterator[int]:
    import domain_coordinator

    # The suite's in-process participants do not come from Graph.start (which cleans): remove the
    # shared-memory files killed participants left (earlier runs, other programs) before the
    # first one exists. Fast DDS's own clean touches no file a live process holds
    # (docs/reliability.md, "A killed node can deafen its peers").
    clean_stale_shared_memory()
    with domain_coordinator.domain_id() as domain:
        previous = os.environ.get(DOMAIN_VAR)
        os.environ[DOMAIN_VAR] = str(domain)
        yield int(domain)
        if previous is None:
            os.environ.pop(DOMAIN_VAR, None)
        else:
            os.environ[DOMAIN_VAR] = previous
