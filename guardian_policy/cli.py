"""The ``guardian-policy`` command line.

    guardian-policy bench {attention,qp,env,data,train,forest,step,finetune,collect,all}  benchmarks
    guardian-policy record RECIPE [--a.b=value ...]          record flights into a LeRobot dataset
    guardian-policy train RECIPE [--a.b=value ...] [--resume] behaviour cloning
    guardian-policy dagger RECIPE [--a.b=value ...] [--rounds=N] cloning, then DAgger rounds
    guardian-policy finetune RECIPE [--a.b=value ...] [--resume] closed-loop fine-tuning (PPO)
    guardian-policy experiment RECIPE [--out=DIR] [--workers=N] the paper's experiment (main job)
    guardian-policy experiment-merge DIR... --out DIR        join runs split by seed range
    guardian-policy demo [--env canyon|forest] [--out DIR]   the pilots flying alone
    guardian-policy play canyon --guardian PATH              fly yourself with the guardian

Each subcommand's own ``--help`` lists its options and their defaults.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys

from guardian_policy import __version__
from guardian_policy.utils.files import write_json

# torch's and proxsuite's OpenMP pools spin while idle and steal each other's cores unless
# told to wait passively; it must be set before either library loads.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

#: benchmark name -> module with ``main(argv) -> dict``
BENCHMARKS = {
    "attention": "guardian_policy.bench.attention",
    "qp": "guardian_policy.bench.qp",
    "env": "guardian_policy.bench.env",
    "data": "guardian_policy.bench.data",
    "train": "guardian_policy.bench.train",
    "forest": "guardian_policy.bench.forest",
    "step": "guardian_policy.bench.step",
    "finetune": "guardian_policy.bench.finetune",
    "collect": "guardian_policy.bench.collect",
}

#: subcommand -> module whose ``main(argv)`` takes the rest of the command line
PASSTHROUGH = {
    "record": ("guardian_policy.recording.record", "record flights into a LeRobot dataset (RECIPE [--a.b=value])"),
    "train": ("guardian_policy.training.train", "behaviour-clone a policy (RECIPE [--a.b=value] [--resume])"),
    "dagger": ("guardian_policy.training.dagger",
               "behaviour cloning, then DAgger rounds: record, train, resumable (RECIPE [--rounds=N])"),
    "finetune": ("guardian_policy.training.finetune",
                 "closed-loop fine-tuning with TorchRL: PPO, asymmetric critic, teacher guidance "
                 "(RECIPE [--a.b=value] [--resume])"),
    "experiment": ("guardian_policy.experiment.run",
                   "the paper's simulation experiment, the main job (RECIPE [--out=DIR] [--workers=N])"),
    "experiment-merge": ("guardian_policy.experiment.merge", "merge experiment runs (DIR... --out DIR)"),
}


def _bench(args: argparse.Namespace) -> int:
    names = list(BENCHMARKS) if args.name == "all" else [args.name]
    results = {}
    for name in names:
        module = importlib.import_module(BENCHMARKS[name])
        print(f"== bench {name} ==", flush=True)
        argv = list(args.rest)
        if name == "env" and args.name == "all":
            argv = ["canyon", *argv]
        results[name] = module.main(argv)
    if args.json:
        write_json(args.json, results, default=str)
    return 0


def _demo(args: argparse.Namespace) -> int:
    # the command line starts without loading another command's modules
    from guardian_policy.apps.demo import run_demo

    run_demo(out=args.out, episodes=args.episodes, seed=args.seed, workers=args.workers, env=args.env)
    return 0


def _play(args: argparse.Namespace) -> int:
    # the command line starts without loading another command's modules
    from guardian_policy.apps.play import run

    print(json.dumps(run(args), indent=2))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="guardian-policy", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"guardian-policy {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    bench = sub.add_parser("bench", help="run a benchmark and print its figures",
                           description="Run a benchmark; options after the name go to it "
                                       "(e.g. `guardian-policy bench attention --help`).")
    bench.add_argument("name", choices=[*BENCHMARKS, "all"], help="which benchmark")
    bench.add_argument("--json", default=None, help="write all figures to this JSON file")
    bench.add_argument("rest", nargs=argparse.REMAINDER, help="options of the benchmark")
    bench.set_defaults(func=_bench)

    for name, (_, text) in PASSTHROUGH.items():
        sub.add_parser(name, help=text)  # listed in --help; main() hands them their arguments

    # the command line starts without loading another command's modules
    from guardian_policy.apps.demo import ENVS as DEMO_ENVS

    demo = sub.add_parser("demo", help="the simulated pilots and the expert flying alone")
    demo.add_argument("--env", default="canyon", choices=sorted(DEMO_ENVS),
                      help="environment: canyon (CanyonRun, the default) or forest (ForestTarget)")
    demo.add_argument("--out", default=None,
                      help="output folder (default outputs/demo; outputs/demo_forest with --env forest)")
    demo.add_argument("--episodes", type=int, default=None, help="episodes per pilot (default 20)")
    demo.add_argument("--seed", type=int, default=None, help="first evaluation seed (default 0)")
    demo.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    demo.set_defaults(func=_demo)

    # the command line starts without loading another command's modules
    from guardian_policy.apps.play import add_arguments as play_arguments

    play = sub.add_parser("play", help="fly yourself with the guardian in the loop")
    play_arguments(play)
    play.set_defaults(func=_play)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``guardian-policy`` console script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in PASSTHROUGH:
        # these parse their own arguments (draccus overrides), --help included
        module = importlib.import_module(PASSTHROUGH[argv[0]][0])
        result = module.main(argv[1:])
        return result if isinstance(result, int) else 0
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (FileNotFoundError, FileExistsError, ValueError) as err:
        # a bad argument or folder, named by the check that caught it: as the recipe
        # commands say it (guardian_policy.utils.recipes), without a traceback
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
