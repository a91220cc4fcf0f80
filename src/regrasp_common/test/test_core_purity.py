"""core/ packages never import rclpy or message packages (STYLE.md)."""

from __future__ import annotations

import re
from pathlib import Path

SRC = Path(__file__).resolve().parents[2]
FORBIDDEN = re.compile(r"^\s*(from|import)\s+(rclpy|\w+_msgs|\w+_srvs|regrasp_interfaces)\b", re.MULTILINE)


def test_core_modules_do_not_import_ros() -> None:
    core_files = sorted(SRC.glob("regrasp_*/regrasp_*/core/*.py"))
    assert len(core_files) >= 10
    offenders = [str(f.relative_to(SRC)) for f in core_files if FORBIDDEN.search(f.read_text())]
    assert offenders == []
