"""Memory per GPU of the `paper` preset under torchrun: weights, gradients, AdamW, EMA, DDP's buckets
and the activations a step keeps for its backward pass, for 1 to 8 GPUs splitting the global batch.

    python benchmarks/bench_paper_memory.py [--batch 2]

Parameters are counted on the meta device (nothing allocated): fp32 weights of the whole model (4 B
each), and for the trainable ones a gradient (4 B), AdamW's two moments (8 B) and DDP's gradient
bucket (4 B); the EMA copies the whole model (4 B). Activations are measured, not guessed: one
Stage 1 and one Stage 2 step of the paper-size models run here on the CPU under bf16 autocast (the
preset's "auto" on an A100) at `--batch` clips per set, with every tensor saved for the backward pass
counted once (autograd's saved-tensor hooks, by storage); twice the batch is measured too, so the
cost of one more clip in every set is read, not assumed. The per-GPU figure is that cost times the
preset's batch over the GPUs (DDP splits every set), plus what does not grow with the batch. The caching allocator's temporaries (one layer's at a time) come on top; CUDA's
own context (about 0.5 GB) too. Run it alone: it builds the 290M-parameter model on the CPU.
Last lines: stage1_gb_per_gpu_{1,2,4,8}=... stage2_gb_per_gpu_{1,2,4,8}=...
"""

import argparse
import time
from dataclasses import replace

import numpy as np
import torch

from minivista.cross_batch import TermGuard, cross_batch_step
from minivista.dualae import PAPER_DUALAE, Discriminator, DualAE, dualae_losses
from minivista.dualae_training import STAGE1_PRESETS
from minivista.style_feature_classifier import StyleClassifier, StyleClassifierConfig
from minivista.tokens import TokenClip, collate
from minivista.vista import VISTA
from minivista.vista_training import STAGE2_PRESETS

GB = 1024 ** 3
VIVIT_DIM, CLIP_DIM, STYLES = 768, 512, 100   # ViViT-B's width, CLIP's text width, 100STYLE's styles
GPUS = (1, 2, 4, 8)


def saved_bytes(step, modules) -> int:
    """Bytes of the distinct storages autograd keeps for the backward pass of `step()`'s graph, the
    fp32 weights of `modules` left out (they are counted as state); their bf16 copies count."""
    weights = {p.untyped_storage().data_ptr() for module in modules for p in module.parameters()}
    storages = {}

    def pack(tensor):
        storage = tensor.untyped_storage()
        if storage.data_ptr() not in weights:
            storages[storage.data_ptr()] = storage.nbytes()
        return tensor
    with torch.autograd.graph.saved_tensors_hooks(pack, lambda tensor: tensor):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            step()
    return sum(storages.values())


def state_bytes(model: torch.nn.Module, trainable_too: torch.nn.Module | None = None) -> dict:
    """Weights, EMA, and for trainable parameters gradients, AdamW moments and DDP buckets, in bytes."""
    parameters = list(model.parameters()) + (list(trainable_too.parameters()) if trainable_too else [])
    total = sum(p.numel() for p in parameters)
    trainable = sum(p.numel() for p in parameters if p.requires_grad)
    return {"parameters": total, "trainable": trainable,
            "bytes": 4 * total + 4 * total + (4 + 8 + 4) * trainable}   # weights, EMA, grad + AdamW + bucket


def stage1_step(batch: int, rng):
    torch.manual_seed(0)
    config = replace(PAPER_DUALAE, video_dim=VIVIT_DIM, num_styles=STYLES)
    model, critic = DualAE(config), Discriminator(config)
    frames = max(STAGE1_PRESETS["paper"].crop_frames)

    def draw(*shape):                  # inputs from the caller's generator, as stage2_step's clips
        return torch.from_numpy(rng.standard_normal(shape).astype(np.float32))

    def step():
        motion, paired, video = draw(batch, frames, 67), draw(batch, frames, 67), draw(batch, 2, frames // 4, VIVIT_DIM)
        losses = dualae_losses(model, critic, motion, paired, video, torch.arange(batch) % STYLES, 0.9, decode_video=False)
        return losses["total"]
    return step, (model, critic)


def stage2_step(batch: int, rng):
    torch.manual_seed(0)
    config = STAGE2_PRESETS["paper"]
    dualae = DualAE(replace(PAPER_DUALAE, video_dim=VIVIT_DIM, num_styles=STYLES))
    latent = dualae.config.latent_dim
    model = VISTA(replace(config.vista, text_dim=CLIP_DIM), dualae)
    classifier = StyleClassifier(StyleClassifierConfig(num_styles=STYLES)).requires_grad_(False)
    longest = model.config.max_tokens                                       # the longest clips: the worst case

    def clips(styled):
        return [TokenClip(str(k), rng.standard_normal((longest, latent)).astype(np.float32),
                          rng.standard_normal((4 * longest, 67)).astype(np.float32), ["a caption"],
                          rng.standard_normal((1, CLIP_DIM)).astype(np.float32), k % STYLES if styled else -1,
                          rng.standard_normal(2 * latent).astype(np.float32) if styled else None) for k in range(batch)]
    batches = {"content": collate(clips(False), rng, "cpu"), "style": collate(clips(True), rng, "cpu"),
               "reference": collate(clips(True), rng, "cpu")}

    def step():
        return cross_batch_step(model, config, batches, classifier, TermGuard(), True)["total"]
    return step, (model, classifier)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--batch", type=int, default=2, help="clips per set in the measured step (and twice that)")
    args = parser.parse_args()
    with torch.device("meta"):
        dualae_meta = DualAE(replace(PAPER_DUALAE, video_dim=VIVIT_DIM, num_styles=STYLES))
        stage1_state = state_bytes(dualae_meta, Discriminator(dualae_meta.config))
        vista_meta = VISTA(replace(STAGE2_PRESETS["paper"].vista, text_dim=CLIP_DIM), DualAE(replace(PAPER_DUALAE, video_dim=VIVIT_DIM)))
        stage2_state = state_bytes(vista_meta)
    # Each set of a step (Stage 1: motion-only and paired crops; Stage 2: content, style and pass 3's
    # references) holds the preset's batch of clips; the presets give every set the same.
    batch = {"stage1": STAGE1_PRESETS["paper"].motion_batch, "stage2": STAGE2_PRESETS["paper"].content_batch}
    assert STAGE1_PRESETS["paper"].video_batch == batch["stage1"] and STAGE2_PRESETS["paper"].style_batch == batch["stage2"]
    figures = {}
    for stage, make, state in (("stage1", stage1_step, stage1_state), ("stage2", stage2_step, stage2_state)):
        start = time.perf_counter()
        measured = {b: saved_bytes(*make(b, np.random.default_rng(0))) for b in (args.batch, 2 * args.batch)}
        per_unit = (measured[2 * args.batch] - measured[args.batch]) / args.batch   # one more clip in every set
        fixed = measured[args.batch] - per_unit * args.batch                        # bf16 copies of the weights
        print(f"{stage}: {state['parameters'] / 1e6:.1f}M parameters ({state['trainable'] / 1e6:.1f}M trained), "
              f"state {state['bytes'] / GB:.2f} GB; saved activations {measured[args.batch] / GB:.3f} GB at {args.batch} clips "
              f"a set, {measured[2 * args.batch] / GB:.3f} GB at {2 * args.batch}: {per_unit / 2 ** 20:.1f} MB per clip a set "
              f"(+{fixed / 2 ** 20:.0f} MB fixed); the preset's {batch[stage]} a set ({time.perf_counter() - start:.0f} s)")
        figures[stage] = {gpus: (state["bytes"] + fixed + per_unit * batch[stage] / gpus) / GB for gpus in GPUS}
    for stage, per_gpu in figures.items():
        print(" ".join(f"{stage}_gb_per_gpu_{gpus}={gb:.1f}" for gpus, gb in per_gpu.items()))


if __name__ == "__main__":
    main()
