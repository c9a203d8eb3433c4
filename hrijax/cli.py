"""Command line: ``hrijax demo`` (the chapter 2 pipeline end to end)."""

from __future__ import annotations

import argparse


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="hrijax", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="generalize synthetic demonstrations, with missing data")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--draws", type=int, default=10, help="random draws per missing-data cell")
    args = parser.parse_args(argv)
    if args.command == "demo":
        if args.draws < 1:
            parser.error("--draws must be >= 1")
        from hrijax import demo as demo_module

        demo_module.run(seed=args.seed, draws=args.draws)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
