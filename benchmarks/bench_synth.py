"""Time to generate the synthetic world's datasets at a scale (default: small).

    python benchmarks/bench_synth.py [--scale small] [--out DIR]

Last line: synth_seconds=<number>.
"""

import argparse
import tempfile
import time

from data_synth import build_datasets
from minivista.config import get_scale


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--scale", default="small")
    parser.add_argument("--out", default=None, help="default: a temporary folder, removed afterwards")
    args = parser.parse_args()
    scale = get_scale(args.scale)
    print(scale.describe())
    with tempfile.TemporaryDirectory() as temporary:
        start = time.perf_counter()
        summary = build_datasets(args.out or temporary, scale, force=True)
        seconds = time.perf_counter() - start
    clips = sum(sum(split.values()) for split in summary["counts"].values())
    print(f"counts: {summary['counts']}")
    print(f"{clips} clips in {seconds:.1f} s ({1000 * seconds / clips:.1f} ms per clip, files included)")
    print(f"synth_seconds={seconds:.1f}")


if __name__ == "__main__":
    main()
