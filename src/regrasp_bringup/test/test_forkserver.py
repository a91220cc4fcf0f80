"""The fork server's warm-up: done once before forking, without initialising ROS."""

from __future__ import annotations

import inspect
import subprocess
import sys
import textwrap


def test_warm_shared_caches_imports_type_supports_and_maps_modules_without_ros() -> None:
    # In a fresh interpreter: the caches it fills are process-wide.
    script = textwrap.dedent("""
        import inspect, sys
        import rclpy
        from regrasp_interfaces.msg import ContactArray
        from std_msgs.msg import String
        from regrasp_bringup.forkserver import warm_shared_caches
        assert ContactArray._TYPE_SUPPORT is None and String._TYPE_SUPPORT is None
        assert not inspect.modulesbyfile
        warm_shared_caches()
        assert ContactArray._TYPE_SUPPORT is not None and String._TYPE_SUPPORT is not None
        assert inspect.getabsfile(rclpy) in inspect.modulesbyfile
        assert not rclpy.ok()  # no context: ROS starts in each child
        print("ok")
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().endswith("ok")


def test_warm_shared_caches_is_idempotent() -> None:
    from regrasp_bringup.forkserver import warm_shared_caches

    warm_shared_caches()
    before = dict(inspect.modulesbyfile)
    warm_shared_caches()
    assert inspect.modulesbyfile == before
