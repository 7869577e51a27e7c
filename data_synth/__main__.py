"""python -m data_synth --out DIR --scale ci|small --seed N"""

import argparse
import json

from minivista.config import SCALES

from .world import build_datasets


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m data_synth", description="Build the synthetic world's datasets.")
    parser.add_argument("--out", required=True, help="folder for the content/, style/ and transfer/ sets")
    parser.add_argument("--scale", choices=sorted(SCALES), default=None, help="size preset (default: $MINIVISTA_SCALE or small)")
    parser.add_argument("--seed", type=int, default=0, help="master seed (default 0)")
    parser.add_argument("--force", action="store_true", help="rebuild even if a finished build is there")
    args = parser.parse_args(argv)
    summary = build_datasets(args.out, args.scale, args.seed, force=args.force)
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
