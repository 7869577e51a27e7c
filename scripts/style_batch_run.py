"""A Stage 2 run with a larger pass-2 batch after the content-first steps (docs/content_style.md §13).

    python scripts/style_batch_run.py --scale small --style-batch 32

§13 found that the context learns to read a styled clip's neighbours only from style clips, and
that the small preset shows it 16 a step in its 1000 mixed steps. This trains the scale's preset with
`--style-batch` clips in pass 2 instead, continuing the default run's kept state at the end of its
content-first steps (those steps draw no style clip, so they are the same), keeping the weights
every 500 steps for scripts/neighbour_learning.py. Prints the run folder.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from minivista import pipeline
from minivista.config import get_scale
from minivista.vista_training import trunk_path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scale", default="small")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--style-batch", type=int, required=True, help="style clips a pass-2 step (the preset's: 16)")
    args = parser.parse_args()
    scale = get_scale(args.scale, args.seed)
    default = pipeline.stage2_config(scale)
    config = replace(default, style_batch=args.style_batch)
    trunk = trunk_path(pipeline.vista_run_dir(scale), default)
    if not trunk.exists():
        raise SystemExit(f"no kept state at {trunk}: train the default run first (python -m minivista train --scale {scale.name})")
    print(f"scale={scale.name} seed={scale.seed} style_batch={config.style_batch} trunk={trunk}", flush=True)
    trainer, _, report = pipeline.vista(scale, config, progress=True, snapshot_every=500, trunk=trunk)
    print(f"run folder {trainer.checkpoint.parent}: {report}")


if __name__ == "__main__":
    main()
