"""Stage 2 training throughput: samples per second and achieved FLOP/s against this machine's matmul rate.

    python benchmarks/bench_train.py --scale small [--device cpu] [--steps 12] [--precision fp32] [--threads N] [--passes]
                                     [--attention-bias alibi] [--vista FIELD=VALUE ...]

FLOPs of a step (forward and backward, every matmul, convolution and attention) are counted by
torch's FlopCounterMode on real batches of the scale; the fp32 matrix-multiply rate is measured in
the same run on square 2048 matrices. Budget (issue 4): flops_fraction >= 0.4, read in fp32 against
the fp32 rate; `--precision bf16` (the small preset's "auto" on a chip with bf16 units) times the
same steps under bf16 autocast, and its fraction is still of the fp32 rate. Two copies started
side by side with `--threads 1` measure what `reproduce`'s two worker processes get. `--passes`
also prints the median ms of a step with every pass and the cycle, without the cycle, and of pass 1
alone. The preset's whole Stage 2 run is projected from pass 1's median for its content-first
steps and the mean step for the rest; budget (issue 17): 25 minutes at the small scale.
`--profile` also prints the operators that take a step's CPU time (torch.profiler over four steps, two
with the cycle), what the time could be won back from.
`--attention-bias alibi` times the transformer with ALiBi's distance penalty (docs/content_style.md §12).
`--vista mar_width=128 mlp_width=256` times a model with those VISTAConfig fields changed (integers), what a
smaller model for a cold start would save a step (docs/course.md).
Last line: train_samples_per_s=<x> flops_fraction=<x>
"""

import argparse
import time
from dataclasses import replace

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from minivista import pipeline
from minivista.config import get_scale
from minivista.cross_batch import TermGuard, cross_batch_step
from minivista.tokens import collate
from minivista.vista import VISTA, VISTAConfig


def matmul_rate(device: str, size: int = 2048, repeats: int = 10) -> float:
    a, b = torch.randn(size, size, device=device), torch.randn(size, size, device=device)
    best = 0.0
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(repeats):
            a @ b
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        best = max(best, repeats * 2 * size ** 3 / (time.perf_counter() - start))
    return best


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--scale", default="small")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--steps", type=int, default=12)
    parser.add_argument("--precision", choices=("fp32", "bf16"), default="fp32")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's own choice)")
    parser.add_argument("--passes", action="store_true", help="also time a step of each pass mix (median ms)")
    parser.add_argument("--profile", action="store_true", help="also print the operators taking the CPU time")
    parser.add_argument("--attention-bias", choices=("none", "alibi"), default="none")
    parser.add_argument("--vista", nargs="*", default=[], metavar="FIELD=VALUE", help="integer VISTAConfig fields to change")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        vista_fields = pipeline.integer_fields(VISTAConfig, args.vista)
    except ValueError as error:
        raise SystemExit(f"error: --vista {error}")
    scale = get_scale(args.scale, 0)
    config = pipeline.stage2_config(scale)
    config = replace(config, vista=replace(config.vista, attention_bias=args.attention_bias, **vista_fields))
    print(scale.describe(), f"attention_bias={args.attention_bias}", " ".join(args.vista))
    dualae, features = pipeline.dualae(scale, args.device, progress=True)  # the world, renders and features first, if missing
    data = pipeline.tokens(scale, dualae, features, pipeline.text_encoder(scale, config))
    vista_config = replace(config.vista, text_dim=data.content["train"][0].text.shape[1])
    model = VISTA(vista_config, dualae, data.latent_mean, data.latent_std).to(args.device).train()
    classifier, _ = pipeline.training_classifier(scale, data, config, args.device)
    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-4)
    rng = np.random.default_rng(0)

    def batches():
        pick = lambda clips, n: [clips[int(i)] for i in rng.integers(len(clips), size=n)]  # noqa: E731
        return {"content": collate(pick(data.content["train"], config.content_batch), rng, args.device),
                "style": collate(pick(data.style["train"], config.style_batch), rng, args.device),
                "reference": collate(pick(data.style["train"], config.content_batch), rng, args.device)}

    def step(batch, run_cycle, variant=config):
        with torch.autocast(torch.device(args.device).type, dtype=torch.bfloat16, enabled=args.precision == "bf16"):
            losses = cross_batch_step(model, variant, batch, classifier, TermGuard(), run_cycle)
        optimizer.zero_grad(set_to_none=True)
        losses["total"].backward()
        optimizer.step()

    fixed = [batches() for _ in range(args.steps)]
    flops = []
    for index in range(2):                       # one step without and one with the cycle pass
        counter = FlopCounterMode(display=False)
        with counter:
            step(fixed[index], run_cycle=index == 1)
        flops.append(counter.get_total_flops())
    step_flops = float(np.mean(flops))           # the cycle pass runs with probability 0.5
    rate = matmul_rate(args.device)
    start = time.perf_counter()
    for index, batch in enumerate(fixed):
        step(batch, run_cycle=index % 2 == 1)
    if args.device.startswith("cuda"):
        torch.cuda.synchronize()
    seconds = (time.perf_counter() - start) / len(fixed)
    samples = config.content_batch + config.style_batch
    achieved = step_flops / seconds
    print(f"{args.precision} step: {seconds * 1000:.0f} ms, {step_flops / 1e9:.1f} GFLOP (no cycle {flops[0] / 1e9:.1f}, "
          f"with cycle {flops[1] / 1e9:.1f}), {torch.get_num_threads()} threads")
    print(f"fp32 matmul rate: {rate / 1e9:.1f} GFLOP/s; achieved: {achieved / 1e9:.1f} GFLOP/s")
    pass_1 = replace(config, use_style_pass=False, use_cycle_pass=False)
    mixes = {"full": (config, True), "no_cycle": (config, False), "pass1": (pass_1, False)}
    step_ms = {}
    for name, (variant, run_cycle) in mixes.items():
        if name != "pass1" and not args.passes:
            continue
        times = []
        for batch in fixed:
            begin = time.perf_counter()
            step(batch, run_cycle, variant)
            times.append(time.perf_counter() - begin)
        step_ms[name] = 1000 * float(np.median(times))
        if args.passes:  # what a step costs with the cycle, without it, and with pass 1 alone (content_first_steps)
            print(f"step_ms_{name}={step_ms[name]:.0f}")
    if args.profile:
        with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as profiler:
            for index, batch in enumerate(fixed[:4]):
                step(batch, run_cycle=index % 2 == 1)
        print(profiler.key_averages().table(sort_by="self_cpu_time_total", row_limit=12))
    # The preset's run: its content-first steps at pass 1's cost, the rest at the mean step's (cycle half the time).
    content_first = config.content_first_steps
    minutes = (content_first * step_ms["pass1"] / 1000 + (config.train.steps - content_first) * seconds) / 60
    print(f"Stage 2 at {scale.name}: {config.train.steps} steps ({content_first} of pass 1 alone) would take {minutes:.1f} min "
          f"(budget 25 min); stage2_run_min={minutes:.1f}")
    print(f"train_samples_per_s={samples / seconds:.2f} flops_fraction={achieved / rate:.3f}")


if __name__ == "__main__":
    main()
