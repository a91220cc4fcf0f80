"""The generated arm+hand URDF."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from regrasp_common.core.robot_model import build_robot_model


def test_21_actuated_joints_with_limits_and_five_fingertips() -> None:
    model = build_robot_model()
    assert model.num_joints == 21
    assert model.joint_names[:7] == tuple(f"lbr_iiwa_joint_{i}" for i in range(1, 8))
    assert len(model.hand_joint_names) == 14
    assert np.all(model.lower_limits < model.upper_limits)
    assert np.all(model.velocity_limits > 0) and np.all(model.effort_limits > 0)
    assert len(model.fingertip_links) == 5
    assert np.all((model.home >= model.lower_limits) & (model.home <= model.upper_limits))


def test_urdf_parses_and_meshes_exist() -> None:
    model = build_robot_model()
    root = ET.fromstring(model.urdf)
    links = {link.get("name") for link in root.findall("link")}
    assert set(model.link_names) == links
    for mesh in root.iter("mesh"):
        assert Path(mesh.get("filename", "")).is_file()
    assert 'filename="file:///' in model.urdf_for_ros()
    # Every hand link has a collision shape (contact needs one).
    for name in model.hand_links:
        link = root.find(f"link[@name='{name}']")
        assert link is not None and link.find("collision") is not None
