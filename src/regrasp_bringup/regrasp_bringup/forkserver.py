"""A fork server for the graph's node processes: import the heavy libraries once, fork each node.

Every node imports the same ~3 CPU-s of libraries (numpy, scipy.spatial, trimesh, rclpy, the
message packages, regrasp_common); started as five ``python -m`` processes on a 2-core
machine they pay that five times at once, which was most of the graph's start-up
(docs/architecture.md, "Start-up"). The fork server imports each node's module once
(without running it), then forks one child per node; the child becomes exactly what
``python -m <module> <args>`` would have been (own session, stdout/stderr to its log,
``sys.argv``, the module run as ``__main__``), sharing the imported modules copy-on-write.
Nothing of ROS is initialised before the fork (``rclpy.init`` runs in the child).

Protocol (one JSON object per line). Graph → server (stdin): ``{"name": N, "module": M,
"args": [...], "log": path or null}``; the server imports ``M`` if not done yet, forks, and
answers (on the reply fd) ``{"name": N, "pid": P}``, or ``{"name": N, "error": "..."}`` if
the import failed (the graph then starts that node as a plain process, which reports the
error in its log). When a child exits: ``{"pid": P, "returncode": C}`` (``Popen``
convention: ``-signal`` if killed). The server exits once its stdin is closed and every
child has been reaped; it dies with the graph's process (PDEATHSIG), and the nodes die with
it, so ``kill -9`` of the graph's process still takes the nodes along.
"""

from __future__ import annotations

import argparse
import atexit
import importlib
import inspect
import json
import os
import runpy
import selectors
import signal
import sys
import traceback
from typing import Any


def _set_pdeathsig() -> None:
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # 1 = PR_SET_PDEATHSIG


TITLE_ROOM = 4096
"""[bytes] the server's command line is padded to this, so a child can show its own there."""


def _set_command_line(words: list[str]) -> None:
    """Make ``/proc/self/cmdline`` (``ps``, ``pgrep -f``) read ``words``, as setproctitle does:
    overwrite the process's original argv area (CPython keeps its own copies of the arguments).
    The area is the server's padded command line; a longer one is cut."""
    import ctypes

    fields = open("/proc/self/stat").read().rsplit(")", 1)[1].split()
    start, end = int(fields[45]), int(fields[46])  # arg_start, arg_end (fields 48 and 49 of stat)
    room = end - start
    text = "\0".join(words).encode()[:room - 1]
    ctypes.memmove(start, text + b"\0" * (room - len(text)), room)


def warm_shared_caches() -> None:
    """Do once, before forking, the work every node would repeat on its own (shared copy-on-write).

    - rclpy's logger finds its caller with ``inspect.getframeinfo``, whose first call maps
      every loaded module to its file (a ``realpath`` of each of ~1500 modules): 0.3-0.6
      CPU-s at each node's first log line.
    - The first publisher, service or action of a message type imports its C type support
      (``__import_type_support__``, a shared library each): ~0.1 CPU-s per node.
    Nothing here initialises ROS (no context, no DDS participant).
    """
    inspect.getframeinfo(sys._getframe())
    for name, module in list(sys.modules.items()):
        parts = name.split(".")
        if len(parts) != 3 or parts[1] not in ("msg", "srv", "action") or not parts[2].startswith("_"):
            continue  # generated messages live in <package>.<msg|srv|action>._<type>
        for value in list(vars(module).values()):
            importer = getattr(type(value), "__import_type_support__", None)
            if isinstance(value, type) and importer is not None and getattr(value, "_TYPE_SUPPORT", 0) is None:
                try:
                    importer()
                except Exception:  # a node that uses the type reports it properly
                    pass


def _child(request: dict[str, Any], close_fds: list[int]) -> None:
    """In the forked child: become ``python -m <module> <args>``; never returns."""
    code = 1
    try:
        signal.set_wakeup_fd(-1)
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        for fd in close_fds:
            os.close(fd)
        os.setsid()
        _set_pdeathsig()
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.close(null)
        if request.get("log"):
            log = os.open(request["log"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(log, 1)
            os.dup2(log, 2)
            os.close(log)
        sys.stdin = open(0, closefd=False)
        if sys.platform.startswith("linux"):  # `top`/`ps -o comm` show the node, not the server
            import ctypes

            name = f"regrasp_{request['name']}".encode()[:15]
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(15, ctypes.c_char_p(name), 0, 0, 0)  # PR_SET_NAME
        try:
            _set_command_line([sys.executable, "-m", request["module"], *request["args"]])
        except (OSError, ValueError, IndexError):
            pass  # cosmetic only
        sys.argv = ["-m", *request["args"]]
        # As `python -m`: the module runs as __main__, not as the copy the server imported.
        sys.modules.pop(request["module"], None)
        try:
            runpy.run_module(request["module"], run_name="__main__", alter_sys=True)
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            if exc.code is not None and not isinstance(exc.code, int):
                print(exc.code, file=sys.stderr)
        except KeyboardInterrupt:
            code = 130
        except BaseException:
            traceback.print_exc()
            code = 1
        atexit._run_exitfuncs()
    except BaseException:
        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def serve(reply_fd: int) -> int:
    replies = os.fdopen(reply_fd, "w", buffering=1)
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda _signum, _frame: None)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the graph stops each node itself
    selector = selectors.DefaultSelector()
    selector.register(sys.stdin.fileno(), selectors.EVENT_READ, "stdin")
    selector.register(wake_r, selectors.EVENT_READ, "child")
    children: set[int] = set()
    buffered = b""
    stdin_open = True

    def send(message: dict[str, Any]) -> None:
        try:
            replies.write(json.dumps(message) + "\n")
            replies.flush()
        except (BrokenPipeError, OSError):
            pass

    def reap() -> None:
        while children:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                children.clear()
                return
            if pid == 0:
                return
            children.discard(pid)
            send({"pid": pid, "returncode": os.waitstatus_to_exitcode(status)})

    while stdin_open or children:
        for key, _events in selector.select():
            if key.data == "child":
                try:
                    os.read(wake_r, 4096)
                except BlockingIOError:
                    pass
                reap()
                continue
            chunk = os.read(sys.stdin.fileno(), 65536)
            if not chunk:
                stdin_open = False
                selector.unregister(sys.stdin.fileno())
                continue
            buffered += chunk
            while b"\n" in buffered:
                line, buffered = buffered.split(b"\n", 1)
                request = json.loads(line)
                try:
                    importlib.import_module(request["module"])
                except BaseException as exc:  # the plain process reports it properly
                    send({"name": request["name"], "error": f"{type(exc).__name__}: {exc}"})
                    continue
                warm_shared_caches()
                sys.stdout.flush()
                sys.stderr.flush()
                pid = os.fork()
                if pid == 0:
                    _child(request, [wake_r, wake_w, reply_fd])
                children.add(pid)
                send({"name": request["name"], "pid": pid})
        reap()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="regrasp_bringup.forkserver", description=__doc__)
    parser.add_argument("--reply-fd", type=int, required=True)
    parser.add_argument("--title-room", default="", help="padding: room for the children's command lines")
    args = parser.parse_args(argv)  # PDEATHSIG: set by the graph before exec
    if sys.platform.startswith("linux"):
        try:  # `ps`/`htop` show a short title, not the padding that keeps room for the children's
            _set_command_line([sys.executable, "-m", "regrasp_bringup.forkserver"])
        except (OSError, ValueError, IndexError):
            pass  # cosmetic only
    return serve(args.reply_fd)


if __name__ == "__main__":
    sys.exit(main())
