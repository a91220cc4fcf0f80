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


def test_the_server_shows_a_short_command_line_not_its_padding() -> None:
    import os
    import time

    from regrasp_bringup.forkserver import TITLE_ROOM

    read_fd, write_fd = os.pipe()
    server = subprocess.Popen([sys.executable, "-m", "regrasp_bringup.forkserver", "--reply-fd", str(write_fd),
                               "--title-room", "_" * TITLE_ROOM], stdin=subprocess.PIPE, pass_fds=(write_fd,))
    os.close(write_fd)
    try:
        deadline = time.monotonic() + 20.0
        words: list[str] = []
        while time.monotonic() < deadline:
            with open(f"/proc/{server.pid}/cmdline", "rb") as handle:
                words = [w.decode() for w in handle.read().split(b"\0") if w]
            if words and "_" * 16 not in "".join(words):
                break
            time.sleep(0.05)
        assert words[1:] == ["-m", "regrasp_bringup.forkserver"], words[:4]
    finally:
        assert server.stdin is not None
        server.stdin.close()  # the server exits once its stdin is closed and it has no children
        server.wait(timeout=20)
        os.close(read_fd)
