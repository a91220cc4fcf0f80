"""The bundled params file (regrasp_bringup/params/regrasp.yaml) against the nodes' own defaults."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import yaml

import regrasp_bringup
from regrasp_planner.core.config import PlannerConfig


def test_params_yaml_carries_every_planner_default() -> None:
    path = Path(regrasp_bringup.__file__).parent / "params" / "regrasp.yaml"
    section = yaml.safe_load(path.read_text())["planner"]["ros__parameters"]
    defaults = PlannerConfig()
    for f in fields(PlannerConfig):
        if f.name == "roadmap_half_widths":  # not a ROS parameter (a config-level constant)
            continue
        assert section[f.name] == getattr(defaults, f.name), f.name
        assert type(section[f.name]) is type(getattr(defaults, f.name)), f.name
    assert section["object"] == "mug"
