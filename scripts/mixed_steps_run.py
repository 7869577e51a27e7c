"""A Stage 2 run that changes the mixed steps only, continuing the default run's content-first trunk (docs/content_style.md §13–14).

    python scripts/mixed_steps_run.py --scale small --style-batch 32       # §13: more style clips a step
    python scripts/mixed_steps_run.py --scale small --mixed-lr-restart     # §14: the mixed steps at the peak rate again
    python scripts/mixed_steps_run.py --scale small --training-seed 1      # §14: the preset's mixed steps, other draws

§13 found that the context learns to read a styled clip's neighbours only from style clips, which
the small preset shows only in its 1000 mixed steps, 16 a step, where the cosine schedule has
already brought the learning rate down to 0.41 of its peak (0.21 on average over those steps).
This trains the scale's preset with the mixed steps changed, continuing the default run's kept
state at the end of its content-first steps (those steps draw no style clip, so they are the
same), keeping the weights every 500 steps for scripts/neighbour_learning.py. `--training-seed`
draws the mixed steps' clips, noise and condition dropout from another seed (a second training of
a recipe on the same trunk), into a folder of its own. Prints the run folder.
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
    parser.add_argument("--style-batch", type=int, default=None, help="style clips a pass-2 step (default: the preset's, 16 at small)")
    parser.add_argument("--mixed-lr-restart", action="store_true", help="begin the cosine decay again from the peak at the mixed steps")
    parser.add_argument("--training-seed", type=int, default=None, help="the mixed steps' draws (default: the world's seed, as the trunk's)")
    args = parser.parse_args()
    scale = get_scale(args.scale, args.seed)
    default = pipeline.stage2_config(scale)
    config = replace(default, style_batch=args.style_batch or default.style_batch, mixed_lr_restart=args.mixed_lr_restart)
    training_seed = scale.seed if args.training_seed is None else args.training_seed
    if config == default and training_seed == scale.seed:
        raise SystemExit("nothing to change: give --style-batch N (another than the preset's), --mixed-lr-restart or --training-seed")
    out = pipeline.vista_run_dir(scale, config=config)
    if training_seed != scale.seed:
        out = out.with_name(f"{out.name}-training-seed-{training_seed}")
    trunk = trunk_path(pipeline.vista_run_dir(scale), default)
    if not trunk.exists():
        raise SystemExit(f"no kept state at {trunk}: train the default run first (python -m minivista train --scale {scale.name})")
    print(f"scale={scale.name} seed={scale.seed} training_seed={training_seed} style_batch={config.style_batch} "
          f"mixed_lr_restart={config.mixed_lr_restart} trunk={trunk}", flush=True)
    trainer, _, report = pipeline.vista(scale, config, out, progress=True, snapshot_every=500, trunk=trunk, seed=training_seed)
    print(f"run folder {trainer.checkpoint.parent}: {report}")


if __name__ == "__main__":
    main()
