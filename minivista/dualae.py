"""The Dual-channel Autoencoder (Stage 1): motion and video into one latent space, one decoder out.

    motion (B, T, 67) ──MotionEncoder──> z_m (B, C, T/4) ─┐
                                                          ├─> Decoder ─> motion (B, T, 67)
    video  (B, 2, T/4, D) ──VideoEncoder──> z_v (B, C, T/4) ┘
                                   └─> concat(mean_t z_v, std_t z_v) ─> MLP ─> style token (B, 512)

Time alignment: the motion encoder halves the frame rate twice (4x); the video features come from
a frozen ViViT whose tubelet step spans 2 rendered frames, rendered at every 2nd motion frame, so
one step is 4 motion frames and z_v has z_m's length by construction (`latent_length`).

Losses (docs/background.md §2), each of which can be switched off:
    reconstruction   SmoothL1(decode(z), x) + velocity term, decoding z_m or z_v (50/50 per step)
    pose             L1 of the joint positions recovered from decoded and true features, pelvis at
                     the origin (metres): the error the MPJPE budget measures, in the units it uses
    path             L1 of the recovered root path (metres): root velocities are tiny in feature
                     space but integrate into the whole path, so this term keeps it from drifting.
                     Kept apart from the pose term, as a path error of 25 cm would otherwise set
                     the sign of every joint's L1 gradient and drown the 3 cm of pose error
    alignment        MSE(z_v, stopgrad(z_m)): the video side moves to the motion side, never back
    style            cross-entropy of a style head on mean_t z_v, and of one on the style token;
                     or, with style_objective="contrastive" (the paper's proposed next step), the
                     supervised contrastive loss on the same two (`supervised_contrastive`)
    adversarial      least-squares GAN on decoded motion, from `adversarial_from` of training
    cycle            MSE(E_m(decode(z)), stopgrad(z)), from `cycle_from` of training
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from einops import rearrange
from torch import nn

from .motion import features_to_joints

DOWNSAMPLE = 4  # motion frames per latent step
STYLE_OBJECTIVES = ("classification", "contrastive")


@dataclass(frozen=True)
class DualAEConfig:
    feature_dim: int = 67              # motion features per frame
    width: int = 192                   # channels of the motion encoder's and decoder's convolutions
    video_width: int = 384             # channels of the video encoder (it runs at T/4, so width is cheap)
    latent_dim: int = 128              # channels C of the latent (B, C, T/4)
    video_dim: int = 128               # ViViT width D of the cached features
    views: int = 2                     # front and left
    num_styles: int = 10               # style classes of the style head
    style_token_dim: int = 512         # the style token Stage 2 injects
    pooling: str = "meanstd"           # "meanstd" (the paper) or "mean" (the ablation)
    dilations: tuple = (9, 3, 1)       # of the residual blocks in every stage
    velocity_weight: float = 0.5       # weight of the velocity term inside reconstruction
    joint_weight: float = 2.0          # weight of the pelvis-aligned joint-position term (metres)
    path_weight: float = 1.0           # weight of the root-path term (metres)
    root_weight: float = 10.0          # extra weight of the root dims 0:4 inside reconstruction
    align_weight: float = 1.0
    style_weight: float = 1.0
    # "classification" (the paper's Stage 1) or "contrastive": the paper's closing proposal, for a
    # continuous style space that allows blending; no style heads then, a supervised contrastive loss.
    style_objective: str = "classification"
    temperature: float = 0.1           # of the contrastive objective (Khosla et al. 2020 train at 0.1)
    adversarial_weight: float = 0.05
    cycle_weight: float = 0.1
    adversarial_from: float = 30 / 120  # fraction of training at which the adversarial loss starts
    cycle_from: float = 70 / 120       # fraction of training at which the latent cycle starts
    use_alignment: bool = True
    use_style: bool = True
    use_adversarial: bool = True
    use_cycle: bool = True

    def __post_init__(self):
        if self.pooling not in ("meanstd", "mean"):
            raise ValueError(f"pooling must be 'meanstd' or 'mean', got {self.pooling!r}")
        if self.style_objective not in STYLE_OBJECTIVES:
            raise ValueError(f"style_objective must be one of {STYLE_OBJECTIVES}, got {self.style_objective!r}")
        if self.temperature <= 0:
            raise ValueError(f"the contrastive temperature must be positive, got {self.temperature}")


# The official code's sizes (docs/background.md §2): convolutions and latent 512 wide, on ViViT-B's 768-d features.
PAPER_DUALAE = DualAEConfig(width=512, latent_dim=512, video_width=512, video_dim=768, style_token_dim=512)


def latent_length(motion_frames: int) -> int:
    if motion_frames % DOWNSAMPLE:
        raise ValueError(f"motion length {motion_frames} must be a multiple of {DOWNSAMPLE}; crop it first")
    return motion_frames // DOWNSAMPLE


# ---------------------------------------------------------------------------------------------
# Building blocks
# ---------------------------------------------------------------------------------------------

class ResidualBlock(nn.Module):
    """x + Conv1x1(SiLU(DilatedConv3(SiLU(x))))."""

    def __init__(self, channels: int, dilation: int):
        super().__init__()
        self.dilated = nn.Conv1d(channels, channels, 3, padding=dilation, dilation=dilation)
        self.mix = nn.Conv1d(channels, channels, 1)

    def forward(self, x):                                                  # (B, C, T)
        return x + self.mix(F.silu(self.dilated(F.silu(x))))


def residual_stack(channels: int, dilations: tuple) -> nn.Sequential:
    return nn.Sequential(*(ResidualBlock(channels, d) for d in dilations))


class MotionEncoder(nn.Module):
    def __init__(self, c: DualAEConfig):
        super().__init__()
        layers = [nn.Conv1d(c.feature_dim, c.width, 3, padding=1)]
        for _ in range(2):  # two stride-2 stages: 4x temporal downsampling
            layers += [nn.Conv1d(c.width, c.width, 4, stride=2, padding=1), residual_stack(c.width, c.dilations)]
        layers += [nn.SiLU(), nn.Conv1d(c.width, c.latent_dim, 3, padding=1)]
        self.net = nn.Sequential(*layers)

    def forward(self, motion):                                             # (B, T, 67)
        return self.net(rearrange(motion, "b t f -> b f t"))               # (B, C, T/4)


class VideoEncoder(nn.Module):
    """Frozen-ViViT step features of both views, standardised, fused by channel concatenation, to the latent.

    The frozen features vary little about large offsets (per channel, a std of about 0.04 about a
    mean of about 0.8 for the tiny backbone), so they are standardised with the training clips'
    statistics first: the first convolution would otherwise spend its learning on the offsets.
    """

    def __init__(self, c: DualAEConfig, feature_mean=None, feature_std=None):
        super().__init__()
        self.views = c.views
        shape = (c.views, 1, c.video_dim)
        self.register_buffer("feature_mean", torch.zeros(shape) if feature_mean is None else torch.as_tensor(feature_mean, dtype=torch.float32).reshape(shape))
        self.register_buffer("feature_std", torch.ones(shape) if feature_std is None else torch.as_tensor(feature_std, dtype=torch.float32).reshape(shape))
        self.net = nn.Sequential(
            nn.Conv1d(c.views * c.video_dim, c.video_width, 3, padding=1), residual_stack(c.video_width, c.dilations),
            residual_stack(c.video_width, c.dilations), nn.SiLU(), nn.Conv1d(c.video_width, c.latent_dim, 3, padding=1))

    def forward(self, video_features):                                     # (B, V, S, D)
        if video_features.dim() != 4 or video_features.shape[1] != self.views:
            raise ValueError(f"video features must be (B, {self.views}, S, D), got {tuple(video_features.shape)}")
        standardised = (video_features - self.feature_mean) / self.feature_std
        return self.net(rearrange(standardised, "b v s d -> b (v d) s"))   # (B, C, S)


class Decoder(nn.Module):
    def __init__(self, c: DualAEConfig):
        super().__init__()
        layers = [nn.Conv1d(c.latent_dim, c.width, 3, padding=1)]
        for _ in range(2):
            layers += [residual_stack(c.width, c.dilations), nn.Upsample(scale_factor=2, mode="nearest"),
                       nn.Conv1d(c.width, c.width, 3, padding=1)]
        layers += [nn.SiLU(), nn.Conv1d(c.width, c.feature_dim, 3, padding=1)]
        self.net = nn.Sequential(*layers)

    def forward(self, latent):                                             # (B, C, T/4)
        return rearrange(self.net(latent), "b f t -> b t f")               # (B, T, 67)


class Discriminator(nn.Module):
    """A small convolutional critic of (normalised) motion: one score per sequence."""

    def __init__(self, c: DualAEConfig):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv1d(c.feature_dim, 128, 4, stride=2, padding=1), nn.LeakyReLU(0.2),
            nn.Conv1d(128, 128, 4, stride=2, padding=1), nn.LeakyReLU(0.2), nn.Conv1d(128, 1, 3, padding=1))

    def forward(self, motion):                                             # (B, T, 67)
        return self.net(rearrange(motion, "b t f -> b f t")).mean(dim=(1, 2))  # (B,)


# ---------------------------------------------------------------------------------------------
# The autoencoder
# ---------------------------------------------------------------------------------------------

class DualAE(nn.Module):
    def __init__(self, config: DualAEConfig | None = None, feature_mean=None, feature_std=None,
                 video_mean=None, video_std=None):
        super().__init__()
        self.config = c = config or DualAEConfig()
        # The normaliser of the feature space it reads and writes, kept with the weights.
        self.register_buffer("feature_mean", torch.as_tensor(feature_mean if feature_mean is not None else torch.zeros(c.feature_dim), dtype=torch.float32))
        self.register_buffer("feature_std", torch.as_tensor(feature_std if feature_std is not None else torch.ones(c.feature_dim), dtype=torch.float32))
        self.motion_encoder = MotionEncoder(c)
        self.video_encoder = VideoEncoder(c, video_mean, video_std)  # (views, video_dim) statistics
        self.decoder = Decoder(c)
        pooled = 2 * c.latent_dim if c.pooling == "meanstd" else c.latent_dim
        self.style_mlp = nn.Sequential(nn.Linear(pooled, c.style_token_dim), nn.SiLU(), nn.Linear(c.style_token_dim, c.style_token_dim))
        if c.style_objective == "classification":  # the contrastive objective compares clips with each other instead
            self.style_head = nn.Linear(c.latent_dim, c.num_styles)       # on mean_t z_v (docs/background.md §2)
            self.token_head = nn.Linear(c.style_token_dim, c.num_styles)  # keeps the token about style

    def encode_motion(self, motion):
        latent_length(motion.shape[1])
        return self.motion_encoder(motion)

    def encode_video(self, video_features):
        return self.video_encoder(video_features)

    def decode(self, latent):
        return self.decoder(latent)

    def decode_each(self, latent, lengths) -> list:
        """Each of a padded batch (B, C, L) decoded alone at its own length n_b: [(4 n_b, 67)].

        The decoder's convolutions see about 100 frames, so decoding the padded batch at once would
        let a motion's last frames read the padding past its end, and so depend on which longer
        prompts share its batch (docs/content_style.md §15). Sequences of one length share a call.
        """
        lengths = [int(n) for n in lengths]
        out: list = [None] * len(lengths)
        for n in sorted(set(lengths)):
            same = [b for b, m in enumerate(lengths) if m == n]
            for b, motion in zip(same, self.decode(latent[same, :, :n])):   # (len(same), 4n, 67)
                out[b] = motion
        return out

    def pool(self, video_latent):
        """Temporal pooling of (B, C, S): concat(mean, std) keeps how the latent varies in time."""
        mean = video_latent.mean(dim=-1)
        if self.config.pooling == "mean":
            return mean
        return torch.cat([mean, video_latent.std(dim=-1, unbiased=False)], dim=-1)

    def to_joints(self, normalized_features):
        """(B, T, 67) normalised features -> (B, T, 22, 3) joints in metres (differentiable)."""
        return features_to_joints(normalized_features * self.feature_std + self.feature_mean)

    def style_token(self, video_latent):
        """(B, C, S) video latent -> (B, style_token_dim)."""
        return self.style_mlp(self.pool(video_latent))


def phase_weights(config: DualAEConfig, progress: float) -> dict[str, float]:
    """The curriculum: which losses are on at `progress` (0..1 of training), and their weights."""
    return {
        "alignment": config.align_weight if config.use_alignment else 0.0,
        "style": config.style_weight if config.use_style else 0.0,
        "adversarial": config.adversarial_weight if config.use_adversarial and progress >= config.adversarial_from else 0.0,
        "cycle": config.cycle_weight if config.use_cycle and progress >= config.cycle_from else 0.0,
    }


ROOT_DIMS = slice(0, 4)  # rotation velocity, X/Z velocity, height


def reconstruction_loss(predicted, target, velocity_weight: float, root_weight: float = 1.0):
    """SmoothL1 on features and on their frame-to-frame change (docs/background.md §2: reconstruction + velocity).

    The root dims get `root_weight` more: the root's X/Z velocity is 2 of 67 dims but integrates
    into the whole path, so a small error there is most of the global joint error.
    """
    weights = torch.ones(predicted.shape[-1], device=predicted.device)
    weights[ROOT_DIMS] = root_weight
    weights = weights / weights.mean()
    position = (F.smooth_l1_loss(predicted, target, reduction="none") * weights).mean()
    change = F.smooth_l1_loss(predicted[:, 1:] - predicted[:, :-1], target[:, 1:] - target[:, :-1], reduction="none")
    return position + velocity_weight * (change * weights).mean()


def joint_losses(decoded_joints, target_joints):
    """(B, T, 22, 3) joints in metres -> (pose, path): L1 with the pelvis at the origin, L1 of the pelvis."""
    pose = (decoded_joints - decoded_joints[..., :1, :]) - (target_joints - target_joints[..., :1, :])
    return pose.abs().mean(), (decoded_joints[..., 0, :] - target_joints[..., 0, :]).abs().mean()


def supervised_contrastive(embeddings, labels, temperature: float):
    """Supervised contrastive loss (Khosla et al. 2020, their L_out^sup) of (B, D) embeddings with (B,) labels.

    With z = embedding / |embedding|, A(i) every other clip of the batch and P(i) those of i's style,

        L = mean_i  -1/|P(i)| sum_{p in P(i)} log( exp(z_i . z_p / t) / sum_{a in A(i)} exp(z_i . z_a / t) )

    over the anchors i that have a positive. A class is pulled together and pushed from the others
    by how similar the clips are, with no class direction fixed: what decides a clip's place is its
    neighbours, the paper's hope for a space whose in-betweens mean something.
    """
    z = F.normalize(embeddings.float(), dim=-1)
    similarity = z @ z.T / temperature                                              # (B, B)
    itself = torch.eye(len(z), dtype=torch.bool, device=z.device)
    log_probability = similarity.masked_fill(itself, float("-inf")).log_softmax(dim=-1)  # over A(i)
    positive = (labels[:, None] == labels[None, :]) & ~itself                      # (B, B): P(i)
    count = positive.sum(dim=-1)                                                    # |P(i)|
    anchored = count > 0
    if not anchored.any():  # no anchor: no term this step (8 clips of 10 styles at the ci scale, about one step in 55)
        return embeddings.sum() * 0.0
    per_anchor = -log_probability.masked_fill(~positive, 0.0).sum(dim=-1)[anchored] / count[anchored]
    return per_anchor.mean()


def dualae_losses(model: DualAE, discriminator: Discriminator, motion, video_motion, video_features, style_labels,
                  progress: float, decode_video: bool) -> dict[str, torch.Tensor]:
    """All generator-side losses of one step; `total` is what the optimiser minimises.

    motion (B, T, 67): motion-only clips (content and style sets); video_motion (B', T, 67) with
    video_features (B', 2, T/4, D) and style_labels (B',): the style set's paired clips.
    """
    c = model.config
    weights = phase_weights(c, progress)
    latent_motion = model.encode_motion(torch.cat([motion, video_motion]))          # (B + B', C, T/4)
    paired_motion_latent = latent_motion[len(motion):]
    latent_video = model.encode_video(video_features)                              # (B', C, T/4)
    if latent_video.shape != paired_motion_latent.shape:
        raise ValueError(f"video latent {tuple(latent_video.shape)} and motion latent {tuple(paired_motion_latent.shape)} "
                         "are not aligned: video features need one step per 4 motion frames")
    # One decoder reads either latent: this step decodes the motion latent or the video one.
    target = torch.cat([motion, video_motion]) if not decode_video else video_motion
    decoded = model.decode(latent_motion if not decode_video else latent_video).float()  # losses in fp32 under autocast
    losses = {"reconstruction": reconstruction_loss(decoded, target, c.velocity_weight, c.root_weight)}
    losses["pose"], losses["path"] = joint_losses(model.to_joints(decoded), model.to_joints(target))
    losses["alignment"] = F.mse_loss(latent_video, paired_motion_latent.detach())  # stop-gradient on the motion side
    token = model.style_token(latent_video)
    if c.style_objective == "classification":
        losses["style"] = (F.cross_entropy(model.style_head(latent_video.mean(-1)), style_labels)
                           + F.cross_entropy(model.token_head(token), style_labels))
    else:
        losses["style"] = (supervised_contrastive(latent_video.mean(-1), style_labels, c.temperature)
                           + supervised_contrastive(token, style_labels, c.temperature))
    losses["adversarial"] = (discriminator(decoded) - 1).pow(2).mean() if weights["adversarial"] else decoded.new_zeros(())
    if weights["cycle"]:
        source = latent_motion if not decode_video else latent_video
        losses["cycle"] = F.mse_loss(model.encode_motion(decoded), source.detach())
    else:
        losses["cycle"] = decoded.new_zeros(())
    losses["total"] = (losses["reconstruction"] + c.joint_weight * losses["pose"] + c.path_weight * losses["path"]
                       + sum(weights[name] * losses[name] for name in weights))
    losses["decoded"] = decoded.detach()
    losses["target"] = target
    return losses


def discriminator_loss(discriminator: Discriminator, real, fake):
    """Least-squares GAN: real towards 1, fake towards 0."""
    return (discriminator(real) - 1).pow(2).mean() + discriminator(fake.detach()).pow(2).mean()
