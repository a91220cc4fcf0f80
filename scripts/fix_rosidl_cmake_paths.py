"""Rewrite the build-machine paths that the ROS 2 pip wheels hard-code in their cmake exports.

The wheels' ``share/*/cmake/export_*__rosidl_generator_pyExport.cmake`` files name the
wheel builder's Python and numpy include directories (``/opt/python/cp311-cp311/...``),
which do not exist here; any package that generates Python bindings against them fails
to configure. We point them at this interpreter's include directories. Idempotent.
"""

from __future__ import annotations

import re
import sys
import sysconfig
from pathlib import Path

import numpy


def fix(prefix: Path) -> int:
    python_include = sysconfig.get_paths()["include"]
    numpy_include = numpy.get_include()
    # Foreign include dirs look like /opt/python/cp311-cp311/include/python3.11 and
    # /opt/python/.../site-packages/numpy/(_)core/include.
    foreign_numpy = re.compile(r"/[^;\"]*?/site-packages/numpy/(?:_core|core)/include")
    foreign_python = re.compile(r"/opt/python/[^;\"]*?/include/python3\.\d+")
    changed = 0
    for path in prefix.glob("share/*/cmake/export_*__rosidl_generator_pyExport.cmake"):
        text = path.read_text()
        new = foreign_numpy.sub(numpy_include, text)
        new = foreign_python.sub(python_include, new)
        if new != text:
            path.write_text(new)
            changed += 1
    return changed


if __name__ == "__main__":
    venv = Path(sys.argv[1] if len(sys.argv) > 1 else sys.prefix)
    print(f"[bootstrap] fixed wheel cmake include paths in {fix(venv)} files")
