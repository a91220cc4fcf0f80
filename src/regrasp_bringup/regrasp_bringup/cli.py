"""The ``regrasp`` command: ``graph``, ``demo`` and ``bench`` (later: ``experiment``, ``report``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from regrasp_common.ros_env import ensure_loopback


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="regrasp", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    graph = sub.add_parser("graph", help="start nodes, each in its own process, until Ctrl-C")
    graph.add_argument("--nodes", default="sim", help="comma-separated node names (default: sim)")
    graph.add_argument("--params", type=Path, default=None, help="ROS 2 params YAML (default: bundled)")
    graph.add_argument("--log-dir", type=Path, default=None, help="write each node's output to DIR/<node>.log")

    demo = sub.add_parser("demo", help="start the graph and run one headless grasp episode")
    demo.add_argument("--object", default="mug")
    demo.add_argument("--seed", type=int, default=7)
    demo.add_argument("--log-dir", type=Path, default=Path("out/demo/logs"))

    bench = sub.add_parser("bench", help="benchmarks that print figures and ratios")
    bench.add_argument("part", choices=["sim", "perception", "belief", "planner"])
    bench.add_argument("--json", type=Path, default=None, help="also write the figures as one flat JSON object")
    return parser


def main(argv: list[str] | None = None) -> int:
    ensure_loopback()
    args = _parser().parse_args(argv)
    if args.command == "graph":
        from regrasp_bringup.graph import run_graph

        nodes = [n.strip() for n in args.nodes.split(",") if n.strip()]
        return run_graph(nodes, params_file=args.params, log_dir=args.log_dir)
    if args.command == "demo":
        from regrasp_bringup.demo import run_demo

        return run_demo(object_name=args.object, seed=args.seed, log_dir=args.log_dir)
    if args.command == "bench":
        from regrasp_bringup.bench import run_bench

        return run_bench(args.part, json_path=args.json)
    return 2


if __name__ == "__main__":
    sys.exit(main())
