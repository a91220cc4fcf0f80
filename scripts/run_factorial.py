#!/usr/bin/env python3
"""Run (or resume) every cell of a factorial study in the order its design.json lists them.

    .venv/bin/python scripts/run_factorial.py docs/results/where_ig_pays

Each entry of ``design.json``'s ``runs`` is one ``regrasp experiment`` command line; a cell
whose folder already holds a study is resumed (``--resume``: the same arguments, checked), so
the script can be stopped at any moment and started again. Each cell's report is written
when it ends, and a line per cell (start, end, wall) goes to ``runs.log`` in the study folder.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(__doc__, file=sys.stderr)
        return 2
    root = Path(argv[0])
    design = json.loads((root / "design.json").read_text())
    regrasp = str(Path(sys.executable).with_name("regrasp"))
    log = root / "runs.log"
    for command in design["runs"]:
        out = Path(command[command.index("--out") + 1])
        args = [regrasp, *command[1:]] + (["--resume"] if (out / "meta.json").exists() else [])
        start = time.time()
        code = subprocess.call(args)
        wall = time.time() - start
        with log.open("a") as handle:
            handle.write(f"{time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime(start))} {out} exit {code} "
                         f"wall {wall:.0f} s\n")
        if code != 0:
            print(f"[factorial] {out}: exit {code}; stopping (run again to resume)", file=sys.stderr)
            return code
        subprocess.call([regrasp, "report", str(out)], stdout=subprocess.DEVNULL)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
