"""What one Stage 1 step costs on this chip, and where it goes: is a slow run the chip or the code?

    python benchmarks/bench_dualae_step.py [--scale small] [--steps 6] [--precision auto|fp32|bf16]

No artifacts needed: the step runs on random inputs of the preset's shapes (its motion and video
batches, both crop lengths, the video latent decoded half the time, every loss on as late in
training), so it answers on a fresh clone. FLOPs are counted by torch's FlopCounterMode and set
against this machine's fp32 matrix-multiply rate (square 2048 matrices, as bench_train.py); each
distinct convolution of the step is timed alone against the same rate, and the profiler splits the
step's time between convolutions and everything else. The preset's run is
projected from the mean step. Last line: dualae_step_ms=<x> flops_fraction=<x> stage1_run_min=<x>
"""

import argparse
import time

import numpy as np
import torch
from bench_train import matmul_rate
from torch.profiler import ProfilerActivity, profile
from torch.utils.flop_counter import FlopCounterMode

from minivista.dualae import Discriminator, DualAE, dualae_losses
from minivista.dualae_training import STAGE1_PRESETS
from minivista.training import native_bf16


def convolution_rates(model: torch.nn.Module, batch, repeats: int = 5) -> list[tuple[str, float]]:
    """Forward and backward GFLOP/s of each distinct convolution the DualAE runs on `batch`, alone."""
    seen = {}

    def record(module, inputs, _output):
        key = (tuple(inputs[0].shape), module.out_channels, module.kernel_size[0], module.stride[0], module.dilation[0])
        seen.setdefault(key, module)
    hooks = [m.register_forward_hook(record) for m in model.modules() if isinstance(m, torch.nn.Conv1d)]
    with torch.no_grad():
        model.decode(model.encode_motion(batch[0]))
        model.encode_video(batch[2])
    for hook in hooks:
        hook.remove()
    rates = []
    for (shape, out_channels, kernel, stride, dilation), module in seen.items():
        x = torch.randn(shape, requires_grad=True)
        output_length = module(x).shape[-1]
        flops = 3 * 2 * shape[0] * shape[1] * out_channels * kernel * output_length   # forward, and backward twice that
        module(x).sum().backward()
        start = time.perf_counter()
        for _ in range(repeats):
            module(x).sum().backward()
        rates.append((f"{shape} -> {out_channels}, k{kernel} s{stride} d{dilation}", flops * repeats / (time.perf_counter() - start)))
    return rates


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--scale", default="small", choices=sorted(STAGE1_PRESETS))
    parser.add_argument("--steps", type=int, default=6, help="timed steps of each crop length")
    parser.add_argument("--precision", choices=("auto", "fp32", "bf16"), default="auto",
                        help="auto: fp32, and bf16 autocast too where the chip has bf16 units (emulated bf16 is far slower)")
    args = parser.parse_args()
    config = STAGE1_PRESETS[args.scale]
    torch.manual_seed(0)
    model, critic = DualAE(config.dualae), Discriminator(config.dualae)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.train.lr)
    c = config.dualae

    def inputs(frames):
        return (torch.randn(config.motion_batch, frames, c.feature_dim), torch.randn(config.video_batch, frames, c.feature_dim),
                torch.randn(config.video_batch, c.views, frames // 4, c.video_dim), torch.randint(c.num_styles, (config.video_batch,)))

    def step(batch, decode_video, precision):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
            losses = dualae_losses(model, critic, *batch, progress=0.9, decode_video=decode_video)
        optimizer.zero_grad(set_to_none=True)
        losses["total"].backward()
        optimizer.step()

    batches = [(inputs(frames), k % 2 == 1) for frames in config.crop_frames for k in range(args.steps)]
    flops = []
    for frames in config.crop_frames:                 # one step of each length, decoding each latent once
        for decode_video in (False, True):
            counter = FlopCounterMode(display=False)
            with counter:
                step(inputs(frames), decode_video, "fp32")
            flops.append(counter.get_total_flops())
    step_flops = float(np.mean(flops))
    rate = matmul_rate("cpu")
    print(f"Stage 1 step at {args.scale}: batches {config.motion_batch} + {config.video_batch}, crops {config.crop_frames}, "
          f"{step_flops / 1e9:.1f} GFLOP on average; {torch.get_num_threads()} threads; native bf16: {native_bf16(torch.device('cpu'))}")
    print(f"fp32 matmul rate: {rate / 1e9:.1f} GFLOP/s")
    both = args.precision == "auto" and native_bf16(torch.device("cpu"))
    for name, conv_rate in convolution_rates(model, inputs(max(config.crop_frames))):
        print(f"  convolution {name:40s} {conv_rate / 1e9:6.1f} GFLOP/s forward and backward ({conv_rate / rate:.2f} of the matmul rate)")
    precisions = ("fp32", "bf16") if both else ("fp32",) if args.precision == "auto" else (args.precision,)
    summary = {}
    for precision in precisions:
        step(*batches[0], precision)                  # warm up
        start = time.perf_counter()
        for batch, decode_video in batches:
            step(batch, decode_video, precision)
        seconds = (time.perf_counter() - start) / len(batches)
        with profile(activities=[ProfilerActivity.CPU]) as profiler:
            for batch, decode_video in batches[:: args.steps]:   # one step of each length
                step(batch, decode_video, precision)
        events = profiler.key_averages()
        total = sum(e.self_cpu_time_total for e in events)
        convolutions = sum(e.self_cpu_time_total for e in events if "convolution" in e.key)
        minutes = config.train.steps * seconds / 60
        summary[precision] = (seconds, step_flops / seconds / rate, minutes)
        print(f"{precision}: {seconds * 1000:.0f} ms a step, {step_flops / seconds / 1e9:.1f} GFLOP/s "
              f"({step_flops / seconds / rate:.2f} of the fp32 matmul rate); convolutions {convolutions / total:.0%} "
              f"of the step's time; the preset's {config.train.steps} steps would take {minutes:.1f} min")
    if len(summary) == 2:
        print(f"bf16 autocast / fp32 step time: {summary['bf16'][0] / summary['fp32'][0]:.2f}")
    seconds, fraction, minutes = summary[precisions[0]]
    print(f"dualae_step_ms={seconds * 1000:.0f} flops_fraction={fraction:.3f} stage1_run_min={minutes:.1f}")


if __name__ == "__main__":
    main()
