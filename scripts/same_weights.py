"""Whether two artifacts folders hold the same weights, tensor for tensor: the check that a refactor
changed no result.

Train with the code before and after the change, one after the other, into the same artifacts path
(run folders' names hash the Stage 1 checkpoint's path), and move each away:

    for tree in BEFORE AFTER; do
      (cd $tree && MINIVISTA_ARTIFACTS=/tmp/run python -m minivista train --scale ci \
         && MINIVISTA_ARTIFACTS=/tmp/run python -m minivista evaluate --scale ci --out /tmp/run/results.json)
      mv /tmp/run /tmp/run-$(basename $tree)
    done
    python scripts/same_weights.py /tmp/run-BEFORE /tmp/run-AFTER

Prints one line per checkpoint (identical or DIFFERENT) and one for results.json; exits 1 if any differs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch


def tensors(value, prefix: str = ""):
    if isinstance(value, dict):
        for key, item in value.items():
            yield from tensors(item, f"{prefix}/{key}")
    elif torch.is_tensor(value):
        yield prefix, value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    args = parser.parse_args()
    files = sorted(path.relative_to(args.before) for path in args.before.rglob("*.pt"))
    if not files:
        raise SystemExit(f"no checkpoints under {args.before}: train into it first (see this script's docstring)")
    differ = False
    for relative in files:
        if not (args.after / relative).exists():
            print(f"MISSING    {relative}")
            differ = True
            continue
        before = dict(tensors(torch.load(args.before / relative, weights_only=False)))
        after = dict(tensors(torch.load(args.after / relative, weights_only=False)))
        same = before.keys() == after.keys() and all(torch.equal(before[key], after[key]) for key in before)
        differ |= not same
        print(f"{'identical' if same else 'DIFFERENT'}  {relative}  ({len(before)} tensors)")
    results = [folder / "results.json" for folder in (args.before, args.after)]
    if all(path.exists() for path in results):
        timeless = [{k: v for k, v in json.loads(path.read_text()).items() if k not in ("seconds", "checkpoint")} for path in results]
        same = timeless[0] == timeless[1]
        differ |= not same
        print(f"{'identical' if same else 'DIFFERENT'}  results.json (timings aside)")
    sys.exit(1 if differ else 0)


if __name__ == "__main__":
    main()
