"""The ``regrasp`` command: ``graph``, ``demo``, ``experiment``, ``report``, ``merge``, ``compare``, ``object`` and ``bench``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

# Only cheap imports here: every command pays them before it starts (the experiment's
# graphs wait for them). The rest is imported by the command that needs it.
from regrasp_bringup.bench import BENCH_PARTS
from regrasp_bringup.experiment import STRATEGIES
from regrasp_common.core.trials import DEFAULT_REGIME, REGIMES
from regrasp_common.ros_env import ensure_loopback



def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="regrasp", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    graph = sub.add_parser("graph", help="start nodes, each in its own process, until Ctrl-C")
    graph.add_argument("--nodes", default="all",
                       help="comma-separated node names, or 'all' (default): sim,perception,belief,planner,orchestrator")
    graph.add_argument("--params", type=Path, default=None, help="ROS 2 params YAML (default: bundled)")
    graph.add_argument("--log-dir", type=Path, default=None, help="write each node's output to DIR/<node>.log")
    graph.add_argument("--restart", choices=("always", "never"), default="never",
                       help="a node that dies: start it again (always) or stop the graph (never, the default)")
    graph.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE", dest="overrides",
                       help="override a node parameter on top of the params file (repeatable, e.g. "
                            "--set belief.init_from_topic=true)")

    demo = sub.add_parser("demo", help="start the whole graph and run one headless re-grasp trial")
    demo.add_argument("--seed", type=int, default=7, help="study seed of the trial (default: 7)")
    demo.add_argument("--strategy", default="regrasp_ig", choices=list(STRATEGIES))
    demo.add_argument("--out", type=Path, default=Path("out/demo"), help="records, report and logs (replaced)")
    demo.add_argument("--no-record", action="store_true", help="skip the MCAP recording (OUT/mcap/)")
    demo.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE", dest="overrides",
                      help="override a node parameter (repeatable, e.g. --set orchestrator.on_contact="
                           "replan_from_contact)")

    experiment = sub.add_parser("experiment", help="paired trials of several strategies, appended as they end")
    experiment.add_argument("--trials", type=int, required=True)
    experiment.add_argument("--strategies", default=",".join(STRATEGIES),
                            help=f"comma-separated, from {', '.join(STRATEGIES)}")
    experiment.add_argument("--seed", type=int, default=0, help="study seed (trial i uses a seed derived from it)")
    experiment.add_argument("--out", type=Path, required=True, help="study directory (trials.csv, report.md, ...)")
    experiment.add_argument("--resume", action="store_true", help="continue the study stored in --out")
    experiment.add_argument("--max-iterations", type=int, default=10)
    experiment.add_argument("--regime", default=DEFAULT_REGIME,
                            help=f"trial regime, from {', '.join(REGIMES)} (default: {DEFAULT_REGIME}); stored in "
                                 "meta.json, checked on --resume")
    experiment.add_argument("--params", type=Path, default=None, help="ROS 2 params YAML (default: bundled)")
    experiment.add_argument("--attach", type=int, default=None, metavar="DOMAIN",
                            help="use a graph already running on ROS_DOMAIN_ID=DOMAIN instead of starting one")
    experiment.add_argument("--verbose", action="store_true", help="print each trial's iteration log")
    experiment.add_argument("--record", action="store_true",
                            help="write one MCAP file per trial to OUT/mcap/ (ROS 2 cdr, schemas embedded)")
    experiment.add_argument("--workers", type=int, default=1, metavar="N",
                            help="run N graphs side by side, each on its own ROS domain (default: 1)")
    experiment.add_argument("--shard", default=None, metavar="I/N",
                            help="run only slice I of N (0 ≤ I < N: the trials t with t %% N == I); "
                                 "join the slices with `regrasp merge`")
    experiment.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE", dest="overrides",
                            help="override a node parameter in every graph of the study (repeatable, e.g. "
                                 "--set planner.k=3 --set orchestrator.graded_contact=false); stored in meta.json "
                                 "and every record, checked on --resume")
    experiment.add_argument("--objects", default="", metavar="A,B,...",
                            help="several objects in one study: trial t runs objects[t %% K] (--trials is the "
                                 "total, e.g. 300 for 100 each of mug,box,cylinder); the summary has one group "
                                 "per object; default: the orchestrator's object parameter")

    report = sub.add_parser("report", help="rebuild DIR/report.md and its plots from DIR/trials.csv")
    report.add_argument("dir", type=Path)
    report.add_argument("--archive", action="store_true",
                        help="also write DIR/records_slim.jsonl.gz (particles kept for the belief plot's "
                             "trial only): the records in a form small enough to commit")

    merge = sub.add_parser("merge", help="join the shard directories of one study into OUT and write its report")
    merge.add_argument("out", type=Path, help="directory of the whole study (new, or an earlier merge of it)")
    merge.add_argument("dirs", type=Path, nargs="+", help="shard directories (regrasp experiment --shard I/N)")

    obj = sub.add_parser("object", help="user objects: make an object.yaml for a mesh, or check one")
    obj_sub = obj.add_subparsers(dest="object_command", required=True)
    new = obj_sub.add_parser("new", help="write DIR/object.yaml (+ the mesh, a PNG) with grasps synthesised for "
                                         "this hand; one line and exit 1 on bad input (nothing written)")
    new.add_argument("mesh", type=Path, help="a watertight (or repairable) mesh in metres, z up (.obj, .stl, .ply, ...)")
    new.add_argument("--name", required=True, help="object name (also names the mesh copy NAME.obj)")
    new.add_argument("--out", type=Path, required=True, help="directory to write (object.yaml, NAME.obj, pregrasp.png)")
    new.add_argument("--density", type=float, default=None,
                     help="[kg/m^3] mass = solid volume x density (default 700: the shipped objects' 600-650, "
                          "for mostly hollow household objects)")
    new.add_argument("--symmetry", default=None, metavar="none|continuous|discrete:N",
                     help="symmetry about the mesh's z axis (default: detected)")
    new.add_argument("--approaches", default="top,side", help="comma-separated, from top,side (default: both)")
    new.add_argument("--poses", type=int, default=6,
                     help="pre-grasps (best by epsilon with the reference closing) given every closing (default 6)")
    new.add_argument("--shortlist", type=int, default=4,
                     help="candidates given the reachability check and the capture probe (default 4)")
    new.add_argument("--attempts", type=int, default=4,
                     help="straight attempts per 1 cm band (0-4 cm) of the search's capture probe (default 4)")
    new.add_argument("--screen", type=int, default=12,
                     help="reachable candidates given the capture screen (a few attempts at 1-3 cm), the "
                          "best SHORTLIST of which get the probe (default 12; 0: no screen)")
    new.add_argument("--screen-attempts", type=int, default=3,
                     help="straight attempts per 1 cm band (1-3 cm) of the capture screen (default 3)")
    new.add_argument("--keep", type=int, default=3, help="grasps written: the best and KEEP-1 alternatives")
    new.add_argument("--seed", type=int, default=0)
    new.add_argument("--force", action="store_true", help="replace an existing DIR/object.yaml")
    new.add_argument("--no-png", action="store_true", help="skip the picture of the pre-grasp")
    new.add_argument("--no-progress", action="store_true", help="no progress bars")
    check = obj_sub.add_parser("check", help="is DIR/object.yaml ready for trials? one line per problem, exit 1 on any")
    check.add_argument("path", type=Path, help="an object.yaml (or a shipped object's name)")
    check.add_argument("--attempts", type=int, default=2,
                       help="straight attempts per 1 cm error band of the capture probe (0 = skip it)")

    bench = sub.add_parser("bench", help="benchmarks that print figures and ratios")
    factorial = sub.add_parser("factorial", help="analyse a factorial study (DIR/design.json: its cells and "
                                                 "comparisons) into DIR/analysis.md, analysis.json, map.png")
    factorial.add_argument("dir", type=Path)
    compare = sub.add_parser("compare", help="several studies side by side (a Markdown table)")
    compare.add_argument("dirs", type=Path, nargs="+", help="study directories; the first is the reference")
    compare.add_argument("--out", type=Path, default=None, help="also write the table to this file")
    compare.add_argument("--paired", metavar="STRATEGY", default=None,
                         help="also pair STRATEGY's trials of each study with the first's (same seeds): "
                              "success (McNemar), attempts ratio (BCa CI), Wilcoxon")

    bench.add_argument("part", choices=list(BENCH_PARTS))
    bench.add_argument("--json", type=Path, default=None, help="also write the figures as one flat JSON object")
    bench.add_argument("--trials", type=int, default=None, help="trials to run (soak: default 200)")
    return parser


def main(argv: list[str] | None = None) -> int:
    ensure_loopback()
    args = _parser().parse_args(argv)
    if args.command == "graph":
        from regrasp_bringup.graph import run_graph

        from regrasp_bringup.graph import ALL_NODES

        from regrasp_bringup.experiment.overrides import extra_args, parse_overrides
        from regrasp_common.core.errors import InvalidInputError

        nodes = list(ALL_NODES) if args.nodes == "all" else [n.strip() for n in args.nodes.split(",") if n.strip()]
        try:
            overrides = parse_overrides(args.overrides, nodes)
        except InvalidInputError as exc:
            print(f"regrasp graph: {exc}", file=sys.stderr)
            return 2
        return run_graph(nodes, params_file=args.params, log_dir=args.log_dir, restart=args.restart,
                         extra_args=extra_args(overrides))
    if args.command == "demo":
        from regrasp_bringup.runner import run_demo

        from regrasp_bringup.experiment.overrides import parse_overrides
        from regrasp_bringup.graph import ALL_NODES
        from regrasp_common.core.errors import InvalidInputError

        try:
            overrides = parse_overrides(args.overrides, ALL_NODES)
        except InvalidInputError as exc:
            print(f"regrasp demo: {exc}", file=sys.stderr)
            return 2
        return run_demo(seed=args.seed, strategy=args.strategy, out=args.out, record=not args.no_record,
                        overrides=overrides)
    if args.command == "experiment":
        from regrasp_bringup.runner import run_experiment

        from regrasp_bringup.experiment.shards import Shard
        from regrasp_common.core.errors import InvalidInputError

        from regrasp_bringup.experiment.overrides import parse_overrides
        from regrasp_bringup.graph import ALL_NODES

        strategies = [s.strip() for s in args.strategies.split(",") if s.strip()]
        objects = [o.strip() for o in args.objects.split(",") if o.strip()]
        try:
            shard = Shard.parse(args.shard) if args.shard is not None else None
            overrides = parse_overrides(args.overrides, ALL_NODES)
        except InvalidInputError as exc:
            print(f"regrasp experiment: {exc}", file=sys.stderr)
            return 2
        return run_experiment(trials=args.trials, strategies=strategies, seed=args.seed, out=args.out,
                              resume=args.resume, max_iterations=args.max_iterations, params_file=args.params,
                              attach_domain=args.attach, verbose=args.verbose, command=["regrasp", *sys.argv[1:]],
                              workers=args.workers, shard=shard, regime=args.regime, overrides=overrides,
                              objects=objects, record=args.record)
    if args.command == "merge":
        from regrasp_bringup.experiment.report import write_report
        from regrasp_bringup.experiment.shards import merge_shards
        from regrasp_common.core.errors import RegraspError

        try:
            merged = merge_shards(args.out, args.dirs, command=" ".join(["regrasp", "merge", str(args.out),
                                                                         *map(str, args.dirs)]))
        except RegraspError as exc:
            print(f"regrasp merge: {exc}", file=sys.stderr)
            return 2
        missing = f"; missing shards {', '.join(map(str, merged.missing))} (a partial study)" if merged.missing else ""
        print(f"merged {len(merged.present)} of {merged.count} shards, {merged.records} records -> {merged.out_dir}/"
              f"{missing}")
        print(f"wrote {write_report(merged.out_dir)}")
        return 0
    if args.command == "report":
        from regrasp_bringup.experiment.report import write_report

        print(f"wrote {write_report(args.dir)}")
        if args.archive:
            from regrasp_bringup.experiment.plots import default_belief_trial
            from regrasp_bringup.experiment.records import TrialStore, write_archive

            trial = default_belief_trial(TrialStore(args.dir, readonly=True).records())
            print(f"wrote {write_archive(args.dir, keep_particles_of=trial)}")
        return 0
    if args.command == "factorial":
        from regrasp_bringup.experiment.factorial import write_analysis

        print(f"wrote {write_analysis(args.dir)}")
        return 0
    if args.command == "compare":
        from regrasp_bringup.experiment.compare import compare_table, paired_table

        from regrasp_common.core.errors import RegraspError

        try:
            table = compare_table(args.dirs)
            if args.paired:
                table += (f"\n\nPaired by trial against {args.dirs[0].name} ({args.paired}):\n\n"
                          + paired_table(args.dirs, args.paired))
        except RegraspError as exc:
            print(f"regrasp compare: {exc}", file=sys.stderr)
            return 2
        print(table)
        if args.out is not None:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(table + "\n")
        return 0
    if args.command == "object" and args.object_command == "new":
        from regrasp_bringup.core.grasp_synthesis import SearchSpace
        from regrasp_bringup.object_new import DEFAULT_DENSITY, NewObjectOptions
        from regrasp_bringup.object_new import main as new_main
        from regrasp_common.core.errors import InvalidInputError

        try:
            space = SearchSpace(approaches=tuple(a.strip() for a in args.approaches.split(",") if a.strip()))
        except InvalidInputError as exc:
            print(f"regrasp object new: --approaches: {exc}", file=sys.stderr)
            return 1
        density = DEFAULT_DENSITY if args.density is None else args.density
        options = NewObjectOptions(name=args.name, out=args.out, density=density, symmetry=args.symmetry,
                                   space=space, poses=args.poses, shortlist=args.shortlist, attempts=args.attempts,
                                   screen=args.screen, screen_attempts=args.screen_attempts,
                                   keep=args.keep, seed=args.seed, force=args.force, render=not args.no_png,
                                   progress=not args.no_progress)
        return new_main(args.mesh, options, command=["regrasp", *(sys.argv[1:] if argv is None else argv)])
    if args.command == "object" and args.object_command == "check":
        from regrasp_bringup.object_check import main as check_main

        return check_main(args.path, attempts=args.attempts)
    if args.command == "bench":
        from regrasp_bringup.bench import run_bench

        return run_bench(args.part, json_path=args.json, trials=args.trials)
    return 2


if __name__ == "__main__":
    sys.exit(main())
