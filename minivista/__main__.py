"""python -m minivista main|render|features|train-dualae|train|sample --scale ci|small --seed N [--device cpu|cuda]

`main` builds the synthetic world (or reuses it), renders clips of the paper's five styles, trains
the model end to end (what is missing) and samples a few prompts in a few styles into --out.
`render` renders both views of every style-set clip. `features` makes the frozen ViViT backbone
(self-supervised, or random if that probes better) and caches its features. `train-dualae` trains
Stage 1 and prints its DUALAE_SUMMARY line. `train` trains Stage 2 (and Stage 1 if missing).
`sample` generates a motion from a prompt and a style reference:

    python -m minivista sample --text "a person walks forward" --style Aeroplane --cfg 3way \
        --s-text 4.5 --s-style 2.0 --length 120 --seed 0 --out walk.gif --joints walk.npy

`student-copy NOTEBOOK OUT` writes a notebook's copy with its exercises' reference solutions hidden.
`train-dualae` and `train` also run under torchrun, one process a GPU (docs/paper_scale.md):

    torchrun --nproc_per_node=2 -m minivista train --scale small [--micro-batches M]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from .config import SCALES, get_scale


def main_command(scale_name: str | None, seed: int, out: Path) -> dict:
    from data_synth import PAPER_STYLES, build_datasets

    from .atomic_io import atomic_write_json
    from .pipeline import world_dir
    from .render import Renderer
    from .viewing import animate_skeletons

    scale = get_scale(scale_name, seed)
    if not scale.synthetic:
        raise ValueError(f"main builds and shows the synthetic world; on the {scale.name!r} scale's real datasets run "
                         "link-world, features, train-dualae and train in turn")
    print(scale.describe())
    start = time.perf_counter()
    world = world_dir(scale)
    summary = build_datasets(world, scale)
    print(f"world: {world} ({json.dumps(summary['counts'])})")
    out.mkdir(parents=True, exist_ok=True)
    walks = [f"{style}_FW_000" for style in ("neutral",) + PAPER_STYLES]
    motions = [np.load(world / "style" / "new_joints" / f"{clip}.npy") for clip in walks]
    with Renderer(scale.render) as renderer:
        videos = {clip: renderer.render_views(motion) for clip, motion in zip(walks, motions)}
    strip = np.concatenate([np.concatenate(list(v[:, len(v[0]) // 2]), axis=0) for v in videos.values()], axis=1)
    from PIL import Image
    Image.fromarray(strip).save(out / "styles_front_left.png")
    gif = animate_skeletons(motions, titles=walks, columns=3).save(out / "styles_walk.gif")
    print(f"world animation: {gif}\nrenders: {out / 'styles_front_left.png'}")
    training = train_command(scale.name, seed, "cpu", None)
    samples = sample_grid(scale, out / "samples", seed)
    result = {"scale": scale.name, "seed": seed, "world": str(world), "counts": summary["counts"],
              "rendered_clips": list(videos), "animation": str(gif), "frames_png": str(out / "styles_front_left.png"),
              "training": training, "samples": samples, "seconds": round(time.perf_counter() - start, 1)}
    atomic_write_json(out / "summary.json", result)
    print("samples:\n" + "\n".join(f"  {s['gif']}  ({s['text']!r}, {s['style']})" for s in samples))
    print(f"summary: {out / 'summary.json'}")
    return result


MAIN_PROMPTS = ("a person walks forward", "a person jumps in place", "a person waves with the right hand")
MAIN_STYLES = ("Aeroplane", "Robot", "Chicken")


def sample_grid(scale, out: Path, seed: int) -> list[dict]:
    """Each of MAIN_PROMPTS in each of MAIN_STYLES with 3-way guidance at the paper's scales."""
    from .guidance import Guidance
    from .pipeline import style_reference, trained_vista
    from .sampling import generate_joints
    from .viewing import animate_skeletons

    model, text_encoder, normalizer, _ = trained_vista(scale, None, "cpu")
    guidance = Guidance(SAMPLE_DEFAULTS["cfg"], SAMPLE_DEFAULTS["s_text"], SAMPLE_DEFAULTS["s_style"])
    results = []
    for style in MAIN_STYLES:
        reference = style_reference(style, scale)
        joints = generate_joints(model, text_encoder, list(MAIN_PROMPTS), [reference] * len(MAIN_PROMPTS),
                                 [120] * len(MAIN_PROMPTS), guidance, seed, normalizer)
        for text, motion in zip(MAIN_PROMPTS, joints):
            name = f"{style}_{text.replace(' ', '_')}.gif"
            gif = animate_skeletons([motion], titles=[f"{text} | {style}"], size=3.2).save(out / name)
            results.append({"gif": str(gif), "text": text, "style": style, "reference_clip": reference.clip_id, "seed": seed})
    return results


def render_command(scale_name: str | None, seed: int) -> dict:
    from . import pipeline

    scale = get_scale(scale_name, seed)
    print(scale.describe())
    result = pipeline.renders(scale, progress=True)
    print(json.dumps(result))
    return result


def features_command(scale_name: str | None, seed: int, device: str) -> dict:
    from . import pipeline

    scale = get_scale(scale_name, seed)
    print(scale.describe())
    path, _, report = pipeline.features(scale, device, progress=True)
    summary = {k: report[k] for k in ("choice", "source", "margin", "probes", "keys", "ssl_seconds") if k in report}
    print(json.dumps(summary, indent=2))
    print(f"features: {path}")
    return summary


def train_dualae_command(scale_name: str | None, seed: int, device: str, out: Path | None, variant: str | None = None,
                         micro_batches: int = 1) -> dict:
    from . import pipeline
    from .data_parallel import finish, from_environment
    from .dualae_training import evaluate, summary_line

    scale = get_scale(scale_name, seed)
    processes, device = from_environment(device, micro_batches)   # torchrun's processes, or this one alone
    if variant:
        trainer, data = pipeline.variant_dualae_run(scale, variant, device, processes.is_main, out, processes)
    else:
        trainer, data = pipeline.dualae_run(scale, device=device, progress=processes.is_main, out=out, processes=processes)
    metrics = {}
    if processes.is_main:  # the held-out evaluation is single-process: rank 0 alone
        metrics = evaluate(trainer.inference_model, data, "test", device)
        print(json.dumps({**metrics, "train_seconds": round(trainer.seconds, 1), "steps": trainer.step,
                          "skipped_steps": trainer.skipped, "processes": processes.world_size}, indent=2))
        print(summary_line(metrics))
    finish(processes)
    return metrics


def train_command(scale_name: str | None, seed: int, device: str, out: Path | None, variant: str | None = None,
                  micro_batches: int = 1, attention_bias: str = "none") -> dict:
    from . import pipeline
    from .data_parallel import finish, from_environment

    scale = get_scale(scale_name, seed)
    config = pipeline.stage2_config(scale)
    config = replace(config, vista=replace(config.vista, attention_bias=attention_bias))
    processes, device = from_environment(device, micro_batches)   # torchrun's processes, or this one alone
    progress = processes.is_main
    stage1 = None
    if variant:
        stage1 = pipeline.variant_dualae_run(scale, variant, device, progress, processes=processes)[0].checkpoint
    trainer, data, report = pipeline.vista(scale, config, out=out, device=device, progress=progress, stage1_checkpoint=stage1,
                                           processes=processes)
    last = trainer.history[-1] if trainer.history else {}
    result = {"checkpoint": str(trainer.checkpoint), "steps": trainer.step, "train_seconds": round(trainer.seconds, 1),
              "skipped_steps": trainer.skipped, "processes": processes.world_size, **report, "last_losses": last}
    if processes.is_main:
        print(json.dumps(result, indent=2))
    finish(processes)
    return result


SAMPLE_DEFAULTS = {"cfg": "3way", "s_text": 4.5, "s_style": 2.0}
GUIDANCE_MODES = ["2way", "3way", "3way-style-first", "3way-text-first", "none"]


def sample_command(args) -> dict:
    from . import pipeline
    from .guidance import Guidance
    from .atomic_io import atomic_save_npy
    from .sampling import check_request, generate_joints, read_style_video, style_from_frames
    from .viewing import animate_skeletons, movie_format, save_frame_strip

    scale = get_scale(args.scale, 0)
    movie_format(args.out)  # the request first: a bad one fails before any model loads
    check_request([args.text], [args.length])
    guidance = Guidance(args.cfg, args.s_text, args.s_style)
    if args.style_video:
        views = read_style_video(args.style_video, scale.render)  # before any model loads: a bad file fails fast
        backbone, _ = pipeline.backbone(scale, args.device)
        reference = style_from_frames(args.style_video.stem, views, backbone, scale.video.feature_batch, args.device)
    else:
        reference = pipeline.style_reference(args.style, scale)
    model, text_encoder, normalizer, _ = pipeline.trained_vista(scale, args.checkpoint, args.device)
    joints = generate_joints(model, text_encoder, [args.text], [reference], [args.length], guidance, args.seed, normalizer,
                             args.temperature, args.device)[0]
    title = f"{args.text} | {reference.name} | {args.cfg} seed {args.seed}"
    gif = animate_skeletons([joints], titles=[title], size=3.2).save(args.out)
    result = {"gif": str(gif), "text": args.text, "style": reference.name, "reference_clip": reference.clip_id,
              "cfg": args.cfg, "s_text": args.s_text, "s_style": args.s_style, "length": args.length, "seed": args.seed}
    if args.joints:
        atomic_save_npy(args.joints, joints.astype(np.float32))
        result["joints"] = str(args.joints)
    if args.style_video:  # what the model saw of the video, to check the crop
        result["reference_frames"] = str(save_frame_strip(views[0], args.out.with_name(args.out.stem + "_reference.png")))
    print(json.dumps(result, indent=2))
    return result


def evaluate_command(args) -> dict:
    from . import pipeline
    from .evaluation_protocol import evaluate_model
    from .guidance import Guidance
    from .atomic_io import atomic_write_json, json_ready
    from .report import flat_evaluation, table2_row, table2_spearman
    from .reproduce import table2_task

    scale = get_scale(args.scale, args.seed)
    config = pipeline.evaluation_config(scale)
    if args.method == "vista":
        model, text_encoder, _, run_config = pipeline.trained_vista(scale, args.checkpoint, args.device)
        checkpoint = args.checkpoint or pipeline.vista_run_dir(scale) / "checkpoint.pt"
        stage1 = Path(run_config["stage1_checkpoint"])
        dualae, features = pipeline.dualae(scale, args.device, checkpoint=stage1)
        data = pipeline.tokens(scale, dualae, features, text_encoder)
        if dualae.config != model.dualae.config or not np.allclose(model.latent_mean.cpu().numpy(), data.latent_mean, atol=1e-4):
            raise ValueError(f"{checkpoint} does not match the {scale.name} world and its DualAE ({stage1}): "
                             "it was trained on other data; pass the scale it was trained at, or train again")
    else:
        if args.checkpoint:
            raise ValueError("--checkpoint names a VISTA run; a baseline is trained (or loaded) in the scale's own run folder")
        model, data, _ = pipeline.baseline(scale, args.method, args.device, progress=True)
        text_encoder, checkpoint = pipeline.text_encoder(scale), pipeline.baseline_run_dir(scale, args.method)
    evaluators = pipeline.evaluators(scale, data, config, args.device)
    settings = pipeline.settings(scale, data, config)
    start = time.perf_counter()
    output = {"method": args.method, "checkpoint": str(checkpoint), "seed": args.seed, "date": time.strftime("%Y-%m-%d"),
              "evaluators": evaluators.report}
    if args.s_style_sweep:
        table2 = []  # Table 2 for this checkpoint, by `reproduce`'s recipe at --s-text
        s_text = 4.5 if args.s_text is None else args.s_text
        for s_style in args.s_style_sweep:
            _, _, guidance, which, replications = table2_task(s_style, config.sweep_replications, s_text)
            table2.append(table2_row(s_style, evaluate_model(model, settings, guidance, evaluators, text_encoder, data, config,
                                                             args.seed, which=which, replications=replications)))
        output.update({"s_text": s_text, "replications": replications, "table2": table2,
                       "spearman": table2_spearman(table2)})
    else:
        default = (Guidance(SAMPLE_DEFAULTS["cfg"], SAMPLE_DEFAULTS["s_text"], SAMPLE_DEFAULTS["s_style"]) if args.method == "vista"
                   else pipeline.baseline_guidance(args.method))
        guidance = Guidance(args.cfg or default.mode, default.s_text if args.s_text is None else args.s_text,
                            default.s_style if args.s_style is None else args.s_style)
        result = evaluate_model(model, settings, guidance, evaluators, text_encoder, data, config, args.seed)
        output.update({"guidance": asdict(guidance), "replications": config.replications,
                       **flat_evaluation(result)})
    output["seconds"] = round(time.perf_counter() - start, 1)
    atomic_write_json(args.out, json_ready(output))
    print(json.dumps(json_ready({k: v for k, v in output.items() if "per_style" not in k}), indent=1))
    print(f"results: {args.out}")
    return output


def reproduce_command(args) -> dict:
    from . import pipeline
    from .reproduce import reproduce

    scale = get_scale(args.scale, args.seed)
    pipeline.evaluation_config(scale)  # fails early on a scale without an evaluation preset
    pipeline.features(scale, args.device, progress=True)
    results = reproduce(scale, args.out, args.device, progress=True, workers=args.workers, rows=tuple(args.rows))
    print((args.out / "results.md").read_text())
    print(f"results: {args.out / 'results.json'}, {args.out / 'results.md'}, plots in {args.out}")
    return results


def link_world_command(args) -> dict:
    from .pipeline import world_dir
    from .real_world import link_world

    scale = get_scale(args.scale, args.seed)
    if scale.synthetic:
        raise ValueError(f"the {scale.name!r} scale's world is synthetic (data_synth builds it); link real data under "
                         "a real-data scale: --scale paper")
    styles = [name.strip() for name in args.styles.split(",")] if args.styles else None
    summary = link_world(args.humanml3d, args.style100, world_dir(scale), styles)
    print(f"world: {world_dir(scale)} ({len(summary['styles'])} styles, {summary['counts']['style']} style clips)")
    return summary


def checked_number(cast, lowest: float, lowest_allowed: bool, example: str):
    """An argparse type: a finite `cast` number above `lowest` (or at it, where allowed), checked
    when the command line is read, before any model is loaded."""
    bound = f"{'>=' if lowest_allowed else '>'} {lowest:g}"

    def parse(text: str):
        try:
            value = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number: give a finite number {bound}, such as {example}") from None
        if not np.isfinite(value) or value < lowest or (value == lowest and not lowest_allowed):
            raise argparse.ArgumentTypeError(f"{text!r}: give a finite number {bound}, such as {example}")
        return value
    return parse


guidance_scale = checked_number(float, 0, True, "4.5")
positive_number = checked_number(float, 0, False, "1.0")
positive_int = checked_number(int, 1, True, "2")


def style_scales(text: str) -> list[float]:
    try:
        scales = [float(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers, e.g. 1,2,3,4,5") from None
    if len(scales) < 2 or any(not np.isfinite(s) or s < 0 for s in scales):
        raise argparse.ArgumentTypeError(f"{text!r}: give at least two finite scales >= 0, e.g. 1,2,3,4,5")
    return scales


VARIANT_HELP = {
    "paper-stage1": ("Stage 1 as the paper trains it: the clean renders alone, both views always, without the default's "
                     "domain randomisation and view dropout (docs/in_the_wild.md)"),
    "contrastive": "Stage 1 with the paper's proposed contrastive style objective in place of classification (docs/in_the_wild.md)",
}
VARIANT_OF_FLAG = {"paper_stage1": "paper", "contrastive": "contrastive"}   # argparse dest -> pipeline.STAGE1_VARIANTS key


def add_variant_flags(command, then: str = "") -> None:
    """--paper-stage1 | --contrastive: a Stage 1 variant of pipeline.STAGE1_VARIANTS (`then`: what follows from it)."""
    flags = command.add_mutually_exclusive_group()
    for flag, text in VARIANT_HELP.items():
        flags.add_argument(f"--{flag}", action="store_true", help=text + then)


def chosen_variant(args) -> str | None:
    return next((variant for flag, variant in VARIANT_OF_FLAG.items() if getattr(args, flag)), None)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m minivista")
    commands = parser.add_subparsers(dest="command", required=True)
    job = commands.add_parser("main", help="build the world, render the paper's styles, write an animation and a summary")
    job.add_argument("--scale", choices=sorted(SCALES), default=None, help="default: $MINIVISTA_SCALE or small")
    job.add_argument("--seed", type=int, default=0)
    job.add_argument("--out", type=Path, default=Path("outputs"))
    render = commands.add_parser("render", help="render both views of every style-set clip (resumable)")
    render.add_argument("--scale", choices=sorted(SCALES), default=None)
    render.add_argument("--seed", type=int, default=0)
    for name, text in (("features", "make the frozen ViViT and cache its features of the style set"),
                       ("train-dualae", "train the Dual-channel Autoencoder (Stage 1) and evaluate it")):
        command = commands.add_parser(name, help=text)
        command.add_argument("--scale", choices=sorted(SCALES), default=None)
        command.add_argument("--seed", type=int, default=0)
        command.add_argument("--device", default="cpu", help="cpu (default) or cuda")
        command.add_argument("--out", type=Path, default=None, help="run folder (default: the scale's artifacts/runs/)")
    add_variant_flags(commands.choices["train-dualae"])
    train = commands.add_parser("train", help="train VISTA (Stage 2; Stage 1 first if missing)")
    train.add_argument("--scale", choices=sorted(SCALES), default=None)
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    train.add_argument("--out", type=Path, default=None, help="run folder (default: the scale's artifacts/runs/)")
    add_variant_flags(train, "; Stage 2 then trains on its tokens")
    train.add_argument("--attention-bias", choices=["none", "alibi"], default="none",
                       help="alibi: a distance penalty on the transformer's attention (docs/content_style.md 12)")
    for command in (commands.choices["train-dualae"], train):
        command.add_argument("--micro-batches", type=positive_int, default=1,
                             help="parts each process computes in turn before an update (gradient accumulation: the "
                                  "same global batch in less memory); under torchrun the processes split the batch too")
    sample = commands.add_parser("sample", help="generate a motion from a prompt and a style reference")
    sample.add_argument("--text", required=True)
    reference = sample.add_mutually_exclusive_group(required=True)
    reference.add_argument("--style", help="a style's name: a held-out reference clip of it")
    reference.add_argument("--style-video", type=Path, help="a video file (.mp4 .webm .mov .avi .mkv .gif; its frames as the "
                           "model saw them go to OUT_reference.png), our renderer's .npz, or a .npy of frames (T, H, W, 3)")
    sample.add_argument("--cfg", choices=GUIDANCE_MODES, default=SAMPLE_DEFAULTS["cfg"])
    sample.add_argument("--s-text", type=guidance_scale, default=SAMPLE_DEFAULTS["s_text"], help="text scale (2-way: its scale s)")
    sample.add_argument("--s-style", type=guidance_scale, default=SAMPLE_DEFAULTS["s_style"], help="style scale (3-way)")
    sample.add_argument("--length", type=int, default=120, help="frames at 20 fps, a multiple of 4 in 40..196")
    sample.add_argument("--temperature", type=positive_number, default=1.0, help="of the diffusion head's noise")
    sample.add_argument("--seed", type=int, default=0)
    sample.add_argument("--out", type=Path, default=Path("sample.gif"), help="the animation: .gif, or .png (animated)")
    sample.add_argument("--joints", type=Path, default=None, help="also write the (T, 22, 3) joints here")
    sample.add_argument("--scale", choices=sorted(SCALES), default=None)
    sample.add_argument("--checkpoint", type=Path, default=None, help="default: the scale's trained run")
    sample.add_argument("--device", default="cpu")
    evaluate = commands.add_parser("evaluate", help="evaluate a trained VISTA: results.json, a key per metric and setting")
    evaluate.add_argument("--scale", choices=sorted(SCALES), default=None)
    evaluate.add_argument("--seed", type=int, default=0)
    evaluate.add_argument("--checkpoint", type=Path, default=None, help="default: the scale's trained run")
    evaluate.add_argument("--method", choices=["vista", "smoodi", "lora-mdm"], default="vista",
                          help="VISTA, or one of the paper's baselines (trained first where missing)")
    evaluate.add_argument("--cfg", choices=GUIDANCE_MODES, default=None,
                          help=f"default: the method's own (VISTA {SAMPLE_DEFAULTS['cfg']}, SMooDi 3way-text-first, LoRA-MDM 2way)")
    evaluate.add_argument("--s-text", type=guidance_scale, default=None, help="default: the method's own")
    evaluate.add_argument("--s-style", type=guidance_scale, default=None, help="default: the method's own")
    evaluate.add_argument("--s-style-sweep", type=style_scales, default=None, metavar="S,S,...",
                          help="instead: the Table 2 sweep, 3-way at --s-text over these s_style (e.g. 1,2,3,4,5)")
    evaluate.add_argument("--device", default="cpu")
    evaluate.add_argument("--out", type=Path, default=Path("results.json"))
    reproduce = commands.add_parser("reproduce", help="train what is missing, evaluate, write the Table 1 and 2 analogues")
    reproduce.add_argument("--scale", choices=sorted(SCALES), default=None)
    reproduce.add_argument("--seed", type=int, default=0)
    reproduce.add_argument("--device", default="cpu")
    reproduce.add_argument("--out", type=Path, default=Path("results"))
    reproduce.add_argument("--workers", type=positive_int, default=None,
                           help="processes that train and sample side by side (default: 2 on a CPU, 1 on a GPU)")
    reproduce.add_argument("--rows", nargs="+", default=(), metavar="ROW",
                           help="only these Table 1 rows (e.g. SMooDi LoRA-MDM), trained and sampled into the full run's "
                                "results.json in --out, once its GT row is reproduced exactly")
    student = commands.add_parser("student-copy", help="a notebook's copy with its exercises' solutions hidden")
    student.add_argument("notebook", type=Path)
    student.add_argument("out", type=Path)
    link = commands.add_parser("link-world", help="make a scale's world over real HumanML3D and 100STYLE (links, no copies)")
    link.add_argument("--humanml3d", type=Path, required=True, help="HumanML3D in its layout (new_joint_vecs/, texts/, ...)")
    link.add_argument("--style100", type=Path, required=True, help="SMooDi's 100STYLE release in the same layout")
    link.add_argument("--styles", default=None, help="comma-separated styles to keep (default: all its ids name)")
    link.add_argument("--scale", choices=sorted(SCALES), default="paper")
    link.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.command == "link-world":
        link_world_command(args)
    elif args.command == "main":
        main_command(args.scale, args.seed, args.out)
    elif args.command == "render":
        render_command(args.scale, args.seed)
    elif args.command == "features":
        features_command(args.scale, args.seed, args.device)
    elif args.command == "train-dualae":
        train_dualae_command(args.scale, args.seed, args.device, args.out, chosen_variant(args), args.micro_batches)
    elif args.command == "train":
        train_command(args.scale, args.seed, args.device, args.out, chosen_variant(args), args.micro_batches,
                      args.attention_bias)
    elif args.command == "sample":
        sample_command(args)
    elif args.command == "evaluate":
        evaluate_command(args)
    elif args.command == "reproduce":
        reproduce_command(args)
    elif args.command == "student-copy":
        from .exercises import student_copy
        print(student_copy(args.notebook, args.out))


if __name__ == "__main__":
    from .text import MissingTextEncoder
    try:
        main()
    except (ValueError, FileNotFoundError, FileExistsError, MissingTextEncoder) as error:  # a user's mistake: the message, no traceback
        raise SystemExit(f"error: {error}") from None
