"""Stage 1 end to end: data, the DualAE's training step and curriculum, and its held-out evaluation.

Training batches mix two sources every step: motion-only crops of the content and style sets
(the motion branch must serve Stage 2's content set) and paired crops of the style set with their
cached video features. Crops start on a latent step (a multiple of 4 motion frames), so a crop of
L motion frames pairs with exactly L / 4 video steps; L alternates between short and long crops.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from .atomic_io import cache_key
from .data import MotionDataset
from .data_parallel import SINGLE, Processes
from .dualae import DOWNSAMPLE, PAPER_DUALAE, Discriminator, DualAE, DualAEConfig, discriminator_loss, dualae_losses
from .metrics import mpjpe
from .motion import Normalizer, features_to_joints
from .probes import linear_probe
from .training import TrainConfig, Trainer, load_checkpoint


@dataclass(frozen=True)
class Stage1Config:
    dualae: DualAEConfig = field(default_factory=DualAEConfig)
    # bf16 autocast where the chip has bf16 units: 1.6x faster convolutions here, so 2800 steps fit 10 min.
    train: TrainConfig = field(default_factory=lambda: TrainConfig(steps=2800, lr=1e-3, ema_decay=0.99, precision="auto"))
    motion_batch: int = 32             # motion-only crops per step
    video_batch: int = 32              # paired (motion, video) crops per step
    # Motion frames per crop, one length per step in turn. The convolutions see about 100 frames,
    # so 40-frame crops alone teach them only positions near a sequence's edge: decoding a whole
    # clip then overshoots the root's speed by 16%. Long crops come from clips that long.
    crop_frames: tuple = (40, 96)
    # Domain randomisation (domain_randomisation.py; off in the paper's recipe, on in the synthetic
    # presets): each paired crop reads its clip's clean features or one of this many randomised filmings.
    randomised_copies: int = 0
    randomisation: str = "file-path"   # which ranges the filmings are drawn from (domain_randomisation.RANGES)
    view_dropout: float = 0.0          # share of paired crops given the front view in both view slots


# The synthetic scales train the video branch with domain randomisation (docs/in_the_wild.md §6):
# each training clip filmed twice more within a video file's path's ranges, and a quarter of the
# crops given one view. Against the paper's recipe (pipeline.STAGE1_VARIANTS["paper"]) it kept a
# video file's style (transfer SRA 0.163 -> 0.490) and one view's (0.229 -> 0.628), gained on every
# geometric shift, and cost nothing on the renders (0.625 -> 0.611, inside the intervals); its
# video branch rebuilds the motion less closely (1.36 -> 2.91 cm), which Stage 2 does not read.
RANDOMISED = dict(randomised_copies=2, randomisation="file-path", view_dropout=0.25)
STAGE1_PRESETS = {
    "ci": Stage1Config(train=TrainConfig(steps=120, lr=1e-3, ema_decay=0.9, checkpoint_every=60, precision="auto"),
                       motion_batch=8, video_batch=8, crop_frames=(40, 64), **RANDOMISED),
    "small": Stage1Config(**RANDOMISED),
    # A few steps of the ci's sizes over real-layout data (docs/paper_scale.md's dry run).
    "dryrun": Stage1Config(train=TrainConfig(steps=8, lr=1e-3, ema_decay=0.9, checkpoint_every=4, precision="auto"),
                           motion_batch=8, video_batch=8, crop_frames=(40, 64)),
    # The paper trains 120 epochs and gives no batch size; these are our guesses for one GPU.
    "paper": Stage1Config(dualae=PAPER_DUALAE, train=TrainConfig(steps=60_000, lr=2e-4, ema_decay=0.999, checkpoint_every=2000,
                                                                 precision="auto"),
                          motion_batch=64, video_batch=64),
}


@dataclass
class TrainingClip:
    id: str
    motion: np.ndarray                 # (T, 67) normalised features
    video: np.ndarray | None = None    # (2, ceil(T/4), D) cached ViViT steps
    style: int = -1                    # index into Stage1Data.styles
    randomised: np.ndarray | None = None  # (copies, 2, ceil(T/4), D): the clip filmed at random (training clips)


@dataclass
class Stage1Data:
    normalizer: Normalizer
    styles: list[str]
    content: dict[str, list[TrainingClip]]  # split -> motion-only clips
    style: dict[str, list[TrainingClip]]    # split -> paired clips


def load_data(world: Path, features: dict, randomised: dict | None = None) -> Stage1Data:
    """Both sets of the `world` folder through `MotionDataset`, the loader that reads real HumanML3D and
    100STYLE too; the style set's clips paired with their cached video `features` (clip id -> (2, S, D))
    and, where given, their `randomised` filmings (clip id -> (copies, 2, S, D), training clips)."""
    world = Path(world)
    styles = json.loads((world / "world.json").read_text())["styles"]
    normalizer = Normalizer.load(world / "content")  # one feature space for every set

    def read(dataset, with_video):
        splits = {}
        for split in ("train", "val", "test"):
            clips = MotionDataset(world / dataset, split, known_styles=tuple(styles))
            splits[split] = [TrainingClip(clip.id, normalizer.normalize(clip.features).astype(np.float32),
                                          features[clip.id] if with_video else None, styles.index(clip.style),
                                          (randomised or {}).get(clip.id) if with_video else None)
                             for clip in clips]
        return splits

    return Stage1Data(normalizer, styles, read("content", False), read("style", True))


def crop_batch(clips: list[TrainingClip], size: int, frames: int, rng: np.random.Generator, with_video: bool,
               randomised: bool = False, view_dropout: float = 0.0):
    """Random aligned crops: motion (B, frames, 67), video (B, 2, frames/4, D), styles (B,).

    `randomised`: each crop's video is the clean features or one of the clip's randomised filmings,
    uniformly; `view_dropout`: that share of crops has the front view in both slots."""
    picks = [clips[int(i)] for i in rng.integers(len(clips), size=size)]
    steps = frames // DOWNSAMPLE
    motions, videos = [], []
    for clip in picks:
        available = len(clip.motion) // DOWNSAMPLE - steps
        start = int(rng.integers(0, available + 1)) if available > 0 else 0
        motion = clip.motion[start * DOWNSAMPLE:(start + steps) * DOWNSAMPLE]
        if len(motion) < frames:  # only clips shorter than the crop: hold the last frame
            motion = np.concatenate([motion, np.repeat(motion[-1:], frames - len(motion), axis=0)])
        motions.append(motion)
        if with_video:
            source = clip.video
            if randomised:
                version = int(rng.integers(len(clip.randomised) + 1))        # 0: the clean render
                source = clip.video if version == 0 else clip.randomised[version - 1]
            video = source[:, start:start + steps]
            if view_dropout and rng.random() < view_dropout:
                video = np.stack([video[0], video[0]])
            if video.shape[1] < steps:
                video = np.concatenate([video, np.repeat(video[:, -1:], steps - video.shape[1], axis=1)], axis=1)
            videos.append(video)
    motion = torch.from_numpy(np.stack(motions))
    if not with_video:
        return motion
    return motion, torch.from_numpy(np.stack(videos)), torch.tensor([c.style for c in picks])


def video_statistics(clips: list[TrainingClip], randomised: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Per view and channel mean and std, (V, D) each, of the training clips' video features; with
    `randomised`, over their randomised filmings too. The clean renders share one backdrop and light,
    so their features vary little (std about 0.04 a channel against 0.7 over the wild filmings): scaled
    by the clean std alone, a wild filming reaches the encoder at 24 standard deviations."""
    versions = [[clip.video] + (list(clip.randomised) if randomised else []) for clip in clips]
    steps = np.concatenate([video for clip_versions in versions for video in clip_versions], axis=1)   # (V, all steps, D)
    return steps.mean(axis=1), steps.std(axis=1) + 1e-6


def described_dualae(config: DualAEConfig) -> dict:
    """The DualAE's config as a run records it (JSON types); the style-objective fields came after the
    first runs and are left out where the objective is the paper's classification."""
    description = json.loads(json.dumps(asdict(config)))
    if config.style_objective == DualAEConfig.style_objective:
        for name in ("style_objective", "temperature"):
            del description[name]
    return description


def described(config: Stage1Config) -> dict:
    """The config as a run records it (JSON types). The randomisation and style-objective fields came
    after the first runs; off (at their defaults) they are left out, so those runs keep their names and resume."""
    description = {**json.loads(json.dumps(asdict(config))), "dualae": described_dualae(config.dualae)}
    if not config.randomised_copies:
        del description["randomisation"]
    for name in ("randomised_copies", "view_dropout"):
        if description[name] == getattr(Stage1Config, name):
            del description[name]
    return description


def run_name(config: Stage1Config, name: str = "dualae") -> str:
    """A run's folder name: `name` and 8 hex digits of its config (training seed and device aside),
    so that a changed config trains afresh."""
    return f"{name}-{cache_key(described(replace(config, train=replace(config.train, seed=0, device='cpu'))), 8)}"


def train_dualae(config: Stage1Config, data: Stage1Data, out: str | Path, backbone_key: str, seed: int = 0,
                 device: str = "cpu", progress: bool = False, processes: Processes = SINGLE) -> Trainer:
    """Train (or resume, or load a finished) DualAE on `data` into the folder `out`; returns the trainer.

    `backbone_key` names the frozen features the data holds (recorded in the checkpoint). Under
    torchrun, `processes` (data_parallel.from_environment) splits each step's batches between them."""
    config = replace(config, train=replace(config.train, device=device, seed=seed))
    video_dim = data.style["train"][0].video.shape[-1]
    if config.randomised_copies and any(c.randomised is None or len(c.randomised) != config.randomised_copies
                                        for c in data.style["train"]):
        raise ValueError(f"the config asks for {config.randomised_copies} randomised filmings of every training clip and the data "
                         "lacks them: load it with pipeline.dualae_data(scale, config=config)")
    dualae_config = replace(config.dualae, num_styles=len(data.styles), video_dim=video_dim)
    torch.manual_seed(config.train.seed)  # the initial weights too: each process's generator starts from a seed of its own
    model = DualAE(dualae_config, data.normalizer.mean, data.normalizer.std,
                   *video_statistics(data.style["train"], config.randomised_copies > 0))
    discriminator = Discriminator(dualae_config)
    d_optimizer = torch.optim.AdamW(discriminator.parameters(), lr=config.train.lr, betas=(0.5, 0.99))
    trainer = Trainer(model, config.train, Path(out) / "checkpoint.pt",
                      run_config={"stage1": described(replace(config, train=None)),
                                  "backbone_key": backbone_key, "dualae": described_dualae(dualae_config)},
                      extra_modules={"discriminator": discriminator}, extra_optimizers={"discriminator": d_optimizer},
                      processes=processes)
    rng = np.random.default_rng([seed, trainer.step])  # one shard draws the whole batch from one stream, as before DDP
    motion_only = data.content["train"] + data.style["train"]

    def long_enough(clips, frames):
        eligible = [c for c in clips if len(c.motion) >= frames]
        return eligible or clips
    pools = {frames: (long_enough(motion_only, frames), long_enough(data.style["train"], frames))
             for frames in config.crop_frames}
    device_ = trainer.device

    def step(index: int, progress_fraction: float, shard) -> dict:
        frames = config.crop_frames[index % len(config.crop_frames)]
        motion_pool, video_pool = pools[frames]
        draw = rng if shard.count == 1 else shard.numpy_rng(seed, index)   # each shard its own clips and crops
        motion = crop_batch(motion_pool, shard.size(config.motion_batch, "motion_batch"), frames, draw, False).to(device_)
        video_motion, video, styles = (t.to(device_) for t in crop_batch(
            video_pool, shard.size(config.video_batch, "video_batch"), frames, draw, True, config.randomised_copies > 0,
            config.view_dropout))
        # Whether the video latent is decoded too is the step's choice, the same in every shard.
        whole_step = rng if shard.count == 1 else np.random.default_rng([seed, index])
        return dualae_losses(model, discriminator, motion, video_motion, video, styles, progress_fraction,
                             decode_video=bool(whole_step.integers(2)))

    def train_critic(shard_losses: list[dict]) -> None:
        if shard_losses[0]["adversarial"].requires_grad:  # the critic trains only once its phase has begun
            d_optimizer.zero_grad(set_to_none=True)
            critic_loss = sum(discriminator_loss(discriminator, losses["target"], losses["decoded"]) for losses in shard_losses)
            (critic_loss / len(shard_losses)).backward()
            processes.average_gradients(discriminator.parameters())   # outside DDP: averaged by hand
            d_optimizer.step()

    trainer.fit(step, progress=progress, description="DualAE", after_step=train_critic)
    return trainer


def load_dualae(path: str | Path, state: dict | None = None) -> DualAE:
    """A trained DualAE (EMA weights) from its checkpoint (or its already loaded `state`)."""
    state = state or load_checkpoint(path)
    model = DualAE(DualAEConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in state["run_config"]["dualae"].items()}))
    model.load_state_dict(state["ema"] if state["ema"] is not None else state["model"])
    return model.eval()


# ---------------------------------------------------------------------------------------------
# Evaluation on held-out clips
# ---------------------------------------------------------------------------------------------

@torch.no_grad()
def evaluate(model: DualAE, data: Stage1Data, split: str = "test", device: str = "cpu") -> dict:
    """Reconstruction errors from each branch (cm, joints recovered from the features), style probes.

    mpjpe_*: mean per-joint position error with the pelvis aligned in every frame (Human3.6M's
    protocol 1, and MoMask's reconstruction MPJPE): the pose's error. path_error_*: the same without
    alignment, so the root's path, integrated from decoded velocities, and its drift count too.
    """
    model = model.to(device).eval()
    errors = {"motion": [], "video": [], "motion_path": [], "video_path": []}
    for clip in data.style[split]:
        frames = len(clip.motion) // DOWNSAMPLE * DOWNSAMPLE
        motion = torch.from_numpy(clip.motion[:frames])[None].to(device)
        video = torch.from_numpy(clip.video[:, : frames // DOWNSAMPLE])[None].to(device)
        truth = features_to_joints(data.normalizer.denormalize(clip.motion[:frames]).astype(np.float64))
        for branch, latent in (("motion", model.encode_motion(motion)), ("video", model.encode_video(video))):
            decoded = data.normalizer.denormalize(model.decode(latent)[0].cpu().numpy()).astype(np.float64)
            joints = features_to_joints(decoded)
            errors[f"{branch}_path"].append(mpjpe(joints, truth, align_pelvis=False))
            errors[branch].append(mpjpe(joints, truth))
    probes = token_probes(model, data, split, device)
    return {"mpjpe_motion_cm": 100 * float(np.mean(errors["motion"])), "mpjpe_video_cm": 100 * float(np.mean(errors["video"])),
            "path_error_motion_cm": 100 * float(np.mean(errors["motion_path"])),
            "path_error_video_cm": 100 * float(np.mean(errors["video_path"])), "clips": len(data.style[split]), **probes}


@torch.no_grad()
def video_latents(model: DualAE, clips: list[TrainingClip], device: str = "cpu") -> list[torch.Tensor]:
    return [model.encode_video(torch.from_numpy(c.video)[None].to(device))[0].cpu() for c in clips]


@torch.no_grad()
def token_probes(model: DualAE, data: Stage1Data, split: str = "test", device: str = "cpu") -> dict:
    """Linear probes of style on the style token, on mean+std pooling and on mean pooling of z_v."""
    train_latents = video_latents(model, data.style["train"], device)
    test_latents = video_latents(model, data.style[split], device)
    train_y = [c.style for c in data.style["train"]]
    test_y = [c.style for c in data.style[split]]
    model = model.to(device)

    def probe(describe):
        train_x = np.stack([describe(z).numpy() for z in train_latents])
        test_x = np.stack([describe(z).numpy() for z in test_latents])
        return linear_probe(train_x, train_y, test_x, test_y)["top1"]

    return {
        "style_probe_top1": probe(lambda z: model.style_token(z[None].to(device))[0].cpu()),
        "probe_meanstd_top1": probe(lambda z: torch.cat([z.mean(-1), z.std(-1, unbiased=False)])),
        "probe_mean_top1": probe(lambda z: z.mean(-1)),
    }


def summary_line(metrics: dict) -> str:
    keys = ("mpjpe_motion_cm", "mpjpe_video_cm", "style_probe_top1", "probe_meanstd_top1", "probe_mean_top1")
    return "DUALAE_SUMMARY " + " ".join(f"{k}={metrics[k]:.4f}" for k in keys)


# The figures a loss ablation reads (notebook 04's section 6, scripts/lesson_stage1_ablation.py)
ABLATION_COLUMNS = ("mpjpe_motion_cm", "mpjpe_video_cm", "path_error_video_cm", "style_probe_top1", "probe_meanstd_top1",
                    "probe_mean_top1")


def ablation_table(rows: dict[str, dict]) -> str:
    """A header of ABLATION_COLUMNS, then one line a row: {row name: `evaluate`'s figures}."""
    lines = [f"{'':16s}" + "".join(f"{column[:20]:>22s}" for column in ABLATION_COLUMNS)]
    lines += [f"{name:16s}" + "".join(f"{row[column]:22.3f}" for column in ABLATION_COLUMNS) for name, row in rows.items()]
    return "\n".join(lines)
