"""The in-the-wild studies of docs/in_the_wild.md: a video file as the reference, and the shifts of a real video.

    python scripts/in_the_wild.py --study video-file --scale small --out docs/video_reference/small.json
    python scripts/in_the_wild.py --study shifts --scale small --out docs/domain_shift/small.json
    python scripts/in_the_wild.py --study blend --scale small --out docs/blend/small.json
    python scripts/in_the_wild.py --study probe --scale small --out docs/domain_shift/probe-small.json
    python scripts/in_the_wild.py --study stage1 --scale small --out docs/domain_shift/stage1-small.json
    python scripts/in_the_wild.py --study shifts --paper-stage1 --scale small --out docs/domain_shift/paper-stage1-small.json
    python scripts/in_the_wild.py --study transfer --contrastive --scale small --out docs/contrastive/transfer-small.json
    python scripts/in_the_wild.py --study blend --contrastive --scale small --out docs/contrastive/blend-small.json

Both read the transfer setting's test sources (their references are style test clips), the trained
Stage 2 run and `reproduce`'s evaluators, at 2-way s = 4.5, and report transfer SRA, R-P3 (top 3),
joint and MPJPE to the paired truth over --seeds sampling seeds (mean and Student's t half-width,
95%), and how far each style token lies from the unshifted one (cosine distance, median over the
references). Each prints its figures as it measures them and writes them all to --out.

`video-file` (3 seeds by default) gives each reference three ways: `two views` (the renderer's
cached front and left views), `front view twice` (as a one-view file gives it) and `video file`
(the clip filmed by a wider camera, twice the distance, 160x160 at 20 fps, written as H.264 and
read back by `sample --style-video`'s path). Then the training render's front view (in both slots)
through one step of that path at a time, as token distance only: the crop's own box, the exact box
(identity), the exact box shifted by one pixel and zoomed by 3%, a 3x3 blur, H.264 at the training
camera.

`shifts` (2 seeds by default) films every reference again under each shift of
`minivista.domain_shift.SHIFTS`, one at a time, then all at once; the row `none` is the unshifted
renders through the same path.

`probe` asks whether the frozen backbone can see the style through randomised filmings at all:
a linear probe of style on its features of 270 training clips, each filmed once under each of
minivista.domain_randomisation.probe_conditions (clean, the file-path draws, each family of a wild
draw alone, the whole wild draw); 72% of the clips train it.

`stage1` films the references under the same shifts and reads them with Stage 1 alone, the paper's
DualAE (pipeline.variant_runs, no domain randomisation) beside the default, domain-randomised one: the share whose style the
DualAE's own style head names, and how far its style token moves. No sampling.

`transfer` (3 seeds by default) samples the unshifted references alone, and probes the run's style
token and pooled video latent for the clip's style and its action (content_style.token_probes).

The default runs' Stage 1 is domain-randomised (about 10 min of renders and features at the small
scale before it trains); `--paper-stage1` runs a study on the runs of the paper's Stage 1 instead,
the clean renders alone (both stages trained first where missing); `--contrastive` on the runs
whose Stage 1 learns style with the contrastive objective (both stages trained first where missing).

`blend` walks the straight line between two references' style tokens (minivista/blend.py) for four
pairs (Aeroplane to Robot, Chicken to Superman, Old to Proud, Drunk to neutral), at nine weights,
on the first 12 transfer prompts: the evaluator's mean probability of each end's style at each
weight, under sampling seed 0 and (its noise) seed 1, and the smoothness verdict.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch

from minivista import pipeline
from minivista.atomic_io import atomic_write_json
from minivista.blend import BLEND_PAIRS, blend_tokens, path_probabilities, path_smoothness
from minivista.content_style import token_probes
from minivista.config import Scale, get_scale
from minivista.domain_shift import (ALL_AT_ONCE, SHIFTS, Shift, file_path_steps, filmed_references, stage1_reading,
                                    token_distance, transfer_scores)
from minivista.data import read_meta
from minivista.domain_randomisation import filmed_style_probe, probe_conditions
from minivista.dualae_training import load_dualae
from minivista.guidance import Guidance
from minivista.render import Renderer
from minivista.reproduce import prepared_data, process_evaluators, process_text_encoder
from minivista.sampling import StyleReference, check_request, read_style_video, reference_token
from minivista.video_features import clip_features
from minivista.video_file import write_video
from minivista.training import load_checkpoint
from minivista.vista_training import load_vista

GUIDANCE = Guidance("2way", 4.5)


@dataclass
class Study:
    scale: Scale
    model: object                  # the trained VISTA
    data: object                   # its DualAE's tokens (TokenData)
    transfer: object               # the transfer setting (evaluation_protocol.Setting)
    references: dict               # clip id -> the two-view StyleReference of the setting
    evaluators: object
    text_encoder: object
    evaluation: object             # the EvaluationConfig
    backbone: object               # the frozen ViViT
    joints_dir: Path               # the style set's new_joints/

    def scores(self, references: dict, seeds: int) -> dict:
        return transfer_scores(self.model, self.transfer, references, GUIDANCE, self.evaluators, self.text_encoder,
                               self.data, self.evaluation, seeds)

    def distance(self, references: dict, unshifted: dict | None = None) -> float:
        unshifted = unshifted or self.references
        return float(np.median([token_distance(self.model, unshifted[c], references[c]) for c in self.references]))


def video_file_study(study: Study, seeds: int, start: float) -> dict:
    scale, batch = study.scale, study.scale.video.feature_batch
    wide = replace(scale.render, resolution=160, camera_distance=2 * scale.render.camera_distance)
    front_twice, from_file, steps = {}, {}, {}
    with tempfile.TemporaryDirectory() as folder, Renderer(wide) as wide_camera, Renderer(scale.render) as training_camera:
        for clip_id, reference in sorted(study.references.items()):
            front = reference.video_features[:1]
            front_twice[clip_id] = replace(reference, video_features=np.concatenate([front, front]))
            joints = np.load(study.joints_dir / f"{clip_id}.npy")
            filmed = write_video(Path(folder) / f"{clip_id}-wide.mp4", wide_camera.render(joints, "front", stride=1), fps=20)
            from_file[clip_id] = replace(reference, video_features=clip_features(
                study.backbone, read_style_video(filmed, scale.render), batch))
            for step, frames in file_path_steps(training_camera.render(joints, "front"), scale.render, Path(folder), clip_id).items():
                steps.setdefault(step, {})[clip_id] = StyleReference(reference.name, clip_id, clip_features(
                    study.backbone, np.stack([frames, frames]), batch))
    print(f"{len(study.references)} reference clips filmed, written and read back in {time.perf_counter() - start:.0f} s",
          flush=True)
    results = {"conditions": {}, "one_step_token_distance": {}}
    for name, references in {"two views": study.references, "front view twice": front_twice, "video file": from_file}.items():
        results["conditions"][name] = {**study.scores(references, seeds), "token_cosine_distance_median": study.distance(references)}
        print(f"{name}: " + json.dumps(results["conditions"][name]), flush=True)
    for step, references in steps.items():
        results["one_step_token_distance"][step] = study.distance(references)
        print(f"token distance, {step}: {results['one_step_token_distance'][step]:.3f}", flush=True)
    return results


def every_shift(study: Study):
    """(shift, what it changes, the references filmed under it, the unshifted filmed references) for
    the row `none`, each shift of SHIFTS, then all at once."""
    unshifted = None
    for shift in (Shift("none"),) + SHIFTS + (ALL_AT_ONCE,):
        references = filmed_references(shift, study.references, study.joints_dir, study.backbone, study.scale.render,
                                       study.scale.video.feature_batch)
        unshifted = unshifted or references
        yield shift, {k: v for k, v in asdict(shift).items() if k != "name" and v != getattr(Shift("none"), k)}, references, unshifted


def shift_study(study: Study, seeds: int, start: float) -> dict:
    results = {"shifts": {}}
    for shift, changed, references, unshifted in every_shift(study):
        results["shifts"][shift.name] = {"shift": changed, **study.scores(references, seeds),
                                         "token_cosine_distance_median": study.distance(references, unshifted)}
        print(f"{shift.name}: " + json.dumps(results["shifts"][shift.name]), flush=True)
    return results


PROBE_CLIPS, PROBE_SEED = 270, 11   # the probe's clips, and the seed of its draws (not the training filmings')


def probe_study(study: Study, seeds: int, start: float) -> dict:
    scale = study.scale
    train = [m for m in read_meta(pipeline.world_dir(scale) / "style") if m["split"] == "train"]
    records = [train[i] for i in np.random.default_rng(scale.seed).permutation(len(train))[:PROBE_CLIPS]]
    results = {"clips": len(records), "probe_top1": {}}
    for name, shift_of in probe_conditions(PROBE_SEED).items():
        results["probe_top1"][name] = filmed_style_probe(study.backbone, records, study.joints_dir, scale.render, shift_of,
                                                         scale.video.feature_batch)
        print(f"{name}: style probe {results['probe_top1'][name]:.3f} ({time.perf_counter() - start:.0f} s)", flush=True)
    return results


def stage1_study(study: Study, seeds: int, start: float) -> dict:
    scale = study.scale
    stage1 = pipeline.variant_dualae_run(scale, "paper")[0].checkpoint
    dualaes = {"paper": load_dualae(stage1), "default": pipeline.dualae(scale)[0]}
    results = {"stage1": {name: str(path) for name, path in (("paper", stage1),
                                                              ("default", pipeline.dualae_run_dir(scale) / "checkpoint.pt"))},
               "shifts": {}}
    for shift, changed, references, unshifted in every_shift(study):
        results["shifts"][shift.name] = {"shift": changed, **{name: stage1_reading(dualae, references, unshifted, study.data.styles)
                                                              for name, dualae in dualaes.items()}}
        print(f"{shift.name}: " + json.dumps({k: v for k, v in results["shifts"][shift.name].items() if k != "shift"}), flush=True)
    print(f"stage1 study in {time.perf_counter() - start:.0f} s", flush=True)
    return results


BLEND_STEPS, BLEND_PROMPTS = 9, 12


def blend_study(study: Study, seeds: int, start: float) -> dict:
    if seeds < 2:
        raise SystemExit("the blend study needs two sampling seeds: the second one is its noise")
    weights = np.linspace(0, 1, BLEND_STEPS)
    texts, frames = study.transfer.texts[:BLEND_PROMPTS], study.transfer.frames[:BLEND_PROMPTS]
    text = study.text_encoder.encode(texts)
    lengths = check_request(texts, frames)                                   # frames -> tokens
    results = {"weights": weights.tolist(), "prompts": texts, "pairs": {}}
    for style_a, style_b in BLEND_PAIRS:
        ends = [reference_token(study.model, pipeline.style_reference(name, study.scale)) for name in (style_a, style_b)]
        tokens = blend_tokens(*ends, weights)
        columns = [study.data.styles.index(name) for name in (style_a, style_b)]
        means = [path_probabilities(study.model, study.evaluators.style, text, lengths, tokens, GUIDANCE, seed)[..., columns].mean(1)
                 for seed in range(seeds)]                                  # per seed: (K, 2), p_A and p_B
        results["pairs"][f"{style_a} -> {style_b}"] = {
            "p_a": [m[:, 0].tolist() for m in means], "p_b": [m[:, 1].tolist() for m in means],
            **path_smoothness(means[0][:, 1], weights, means[1][:, 1])}
        print(f"{style_a} -> {style_b}: p_b seed 0 {np.round(means[0][:, 1], 3).tolist()}; "
              + json.dumps({k: v for k, v in results["pairs"][f"{style_a} -> {style_b}"].items() if k not in ("p_a", "p_b")}),
              flush=True)
    print(f"blend study in {time.perf_counter() - start:.0f} s", flush=True)
    return results


def transfer_study(study: Study, seeds: int, start: float) -> dict:
    results = {"transfer": study.scores(study.references, seeds), "token_probes": token_probes(study.model, study.data)}
    print(json.dumps(results), flush=True)
    return results


STUDIES = {"video-file": (video_file_study, 3), "shifts": (shift_study, 2), "blend": (blend_study, 2),
           "stage1": (stage1_study, 0), "probe": (probe_study, 0), "transfer": (transfer_study, 3)}  # name: (function, default seeds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--study", choices=sorted(STUDIES), required=True)
    parser.add_argument("--scale", default="small")
    parser.add_argument("--seed", type=int, default=0, help="the world's seed")
    parser.add_argument("--run", type=Path, default=None, help="a Stage 2 run folder (default: the scale's trained run)")
    variants = parser.add_mutually_exclusive_group()
    variants.add_argument("--paper-stage1", action="store_true",
                          help="the runs of the paper's Stage 1, without domain randomisation, instead (pipeline.variant_runs; "
                               "trained first where missing)")
    variants.add_argument("--contrastive", action="store_true",
                          help="the runs of the contrastive Stage 1 instead (pipeline.variant_runs; trained first where missing)")
    parser.add_argument("--seeds", type=int, default=None, help="sampling seeds per condition (video-file 3, shifts 2, blend 2, transfer 3)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    function, default_seeds = STUDIES[args.study]
    seeds = default_seeds if args.seeds is None else args.seeds
    scale = get_scale(args.scale, args.seed)
    start = time.perf_counter()
    variant = "paper" if args.paper_stage1 else "contrastive" if args.contrastive else None
    run = pipeline.variant_runs(scale, variant, progress=True)[1].checkpoint.parent if variant else args.run or pipeline.vista_run_dir(scale)
    print(f"study={args.study} scale={scale.name} seed={scale.seed} run={run} sampling seeds {list(range(seeds))} "
          f"threads={torch.get_num_threads()}", flush=True)
    # The run's own DualAE makes its tokens and the settings' references (the evaluators stay the default's).
    state = load_checkpoint(run / "checkpoint.pt")
    data = prepared_data(scale, Path(state["run_config"]["stage1_checkpoint"]), "cpu")
    transfer = pipeline.settings(scale, data)["transfer"]
    study = Study(scale, load_vista(run / "checkpoint.pt", state=state).eval(), data, transfer, {r.clip_id: r for r in transfer.references},
                  process_evaluators(scale, "cpu"), process_text_encoder(scale), pipeline.evaluation_config(scale),
                  pipeline.backbone(scale)[0], pipeline.world_dir(scale) / "style" / "new_joints")
    results = {"study": args.study, "scale": scale.name, "seed": scale.seed, "run": str(run), "guidance": asdict(GUIDANCE),
               "seeds": seeds, "references": len(study.references), "prompts": len(transfer.texts),
               **function(study, seeds, start)}
    results["seconds"] = round(time.perf_counter() - start, 1)
    atomic_write_json(args.out, results)
    print(f"wrote {args.out} in {results['seconds']:.0f} s")


if __name__ == "__main__":
    main()
