"""Command line: ``hrijax list``, ``hrijax reproduce [NAMES...]``, ``hrijax demo``."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def _reproduce(args) -> int:
    from hrijax.runner import (
        EXPERIMENTS,
        ResultStore,
        config_to_dict,
        load_config,
        load_experiment,
        parse_set,
    )

    names = args.names or list(EXPERIMENTS)
    overrides = parse_set(args.set)
    for name in names:
        module, path = load_experiment(name)
        config = load_config(module.Config, path, quick=args.quick, overrides=overrides)
        store = ResultStore(Path(args.out), name, config_to_dict(config), force=args.force)
        print(f"== {name}: {EXPERIMENTS[name]}  ->  {store.dir}")
        t0 = time.perf_counter()
        summary = module.run(config, store)
        print(summary)
        print(f"   ({time.perf_counter() - t0:.1f} s)")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="hrijax", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the experiments")
    rep = sub.add_parser("reproduce", help="rerun thesis experiments (default: all)")
    rep.add_argument("names", nargs="*", help="experiments to run (see `hrijax list`)")
    rep.add_argument("--quick", action="store_true", help="small, fast settings")
    rep.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config key")
    rep.add_argument("--out", default="results", help="output folder (default: results)")
    rep.add_argument("--force", action="store_true", help="recompute finished cells")
    demo = sub.add_parser("demo", help="generalize synthetic demonstrations, with missing data")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--draws", type=int, default=10, help="random draws per missing-data cell")
    args = parser.parse_args(argv)
    if args.command == "list":
        from hrijax.runner import EXPERIMENTS

        for name, text in EXPERIMENTS.items():
            print(f"{name:<14} {text}")
        return 0
    if args.command == "reproduce":
        from hrijax.runner.config import ConfigError

        try:
            return _reproduce(args)
        except ConfigError as err:  # a bad name, key or value: the message is enough
            print(f"hrijax reproduce: {err}", file=sys.stderr)
            return 2  # anything else raised inside a run is a bug: its traceback shows
    if args.draws < 1:
        parser.error("--draws must be >= 1")
    from hrijax import demo as demo_module

    demo_module.run(seed=args.seed, draws=args.draws)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
