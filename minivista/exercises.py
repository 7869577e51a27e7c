"""Exercises: check a student's function against the package's, and make a student's copy of a notebook.

Every notebook ends with exercises. An implement-it exercise is a code cell tagged `solution` that
defines a function, then a cell that calls one of the `check_*` helpers below: the helper runs the
student's function and the package's on the same random inputs (seeded) and prints that they agree,
or raises `ExerciseMismatch` saying on which input and by how much they first disagree. The
notebooks ship with reference solutions in those cells and CI runs them, so an exercise cannot rot.

`python -m minivista student-copy NOTEBOOK OUT` writes a student's copy: in each solution cell what
follows the `SOLUTION_MARKER` line becomes `raise NotImplementedError(...)` (the signature and the
docstring above it stay), cells tagged `answer` (the written answers to predict-then-run questions)
are removed, and every output is cleared.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from .atomic_io import atomic_write_text

SOLUTION_MARKER = "# --- reference solution: a student copy replaces the lines below ---"
STUDENT_STUB = 'raise NotImplementedError("write this yourself, then run the check below")'


class ExerciseMismatch(AssertionError):
    """The student's function and the package's disagree (the message says where)."""


def as_float64(value) -> np.ndarray:
    """A tensor, array or list of numbers as float64, without a float32 detour (torch's default for lists)."""
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().numpy()
    return np.asarray(value, dtype=np.float64)


def compare(student: Callable, reference: Callable, cases: list[tuple], what: str, tolerance: float = 1e-6) -> str:
    """Run both functions on each case's arguments; raise at the first case they disagree on."""
    largest = 0.0
    for number, arguments in enumerate(cases):
        expected = as_float64(reference(*copy.deepcopy(arguments)))
        try:
            got = as_float64(student(*copy.deepcopy(arguments)))
        except NotImplementedError:
            raise
        except Exception as error:  # a student's bug: say which input made it
            raise ExerciseMismatch(f"{what}: your function raised {type(error).__name__}: {error} on input {number}") from error
        if got.shape != expected.shape:
            raise ExerciseMismatch(f"{what}: on input {number} your result has shape {got.shape}, expected {expected.shape}")
        difference = float(np.abs(got - expected).max()) if got.size else 0.0
        if not np.isfinite(got).all() or difference > tolerance * max(1.0, float(np.abs(expected).max())):
            raise ExerciseMismatch(f"{what}: on input {number} your result differs by up to {difference:.3g} "
                                   f"(tolerance {tolerance:g}); first values {got.ravel()[:4]} against {expected.ravel()[:4]}")
        largest = max(largest, difference)
    report = f"correct: {what} agrees on {len(cases)} random inputs (largest difference {largest:.1e})"
    print(report)
    return report


# -------------------------------------------------------------------------------------------------
# The checks, notebook by notebook
# -------------------------------------------------------------------------------------------------

def check_forward_kinematics(student: Callable) -> str:
    """01: student(rotations (22, 3) axis-angle, root (3,)) -> (22, 3) positions, as skeleton.forward_kinematics."""
    from .skeleton import forward_kinematics
    rng = np.random.default_rng(0)
    cases = [(rng.normal(0, 0.6, (22, 3)), rng.normal(0, 1, 3)) for _ in range(8)]
    return compare(student, forward_kinematics, cases, "forward kinematics", 1e-9)


def check_group_std(student: Callable) -> str:
    """01: student(frames (N, 67)) -> (67,) std averaged within MARDM's four groups, as Normalizer.fit."""
    from .motion import Normalizer
    rng = np.random.default_rng(1)
    cases = [(rng.normal(0, rng.uniform(0.1, 3, 67), (40 + 10 * k, 67)),) for k in range(5)]
    return compare(student, lambda frames: Normalizer.fit([frames]).std, cases, "group-averaged std", 1e-5)


def check_capsule_frames(student: Callable) -> str:
    """02: student(joints (T, 22, 3)) -> (T, 21, 3, 5) bone matrices M_b = [side_a, side_b, axis, unit axis, start]
    that pose the capsule body's vertices as CapsuleBody.pose does (side_a = helper x unit, normalised, with
    helper +Y unless the bone is within 26 degrees of vertical, then +X; side_b = unit x side_a)."""
    from .render import CapsuleBody
    from .skeleton import rest_joints
    body = CapsuleBody(limb_radius=0.05)
    capsule_vertices = len(body.capsule_local) * 21
    rng = np.random.default_rng(5)
    cases = [(rest_joints()[None] + rng.normal(0, 0.08, (3, 22, 3)),) for _ in range(4)]
    return compare(lambda joints: np.einsum("tbik,vk->tbvi", student(joints), body.capsule_local).reshape(len(joints), -1, 3),
                   lambda joints: body.pose(joints)[:, :capsule_vertices], cases, "the capsules posed by your M_b", 1e-9)


def small_vivit():
    from .vivit import ViViT, ViViTConfig
    torch.manual_seed(0)
    return ViViT(ViViTConfig(image_size=32, num_frames=4, tubelet=(2, 8, 8), width=16, depth=1, heads=2, mlp_dim=16)).eval()


def check_attention(student: Callable) -> str:
    """03: student(x (B, N, D), attention) -> multi-head softmax(Q K^T / sqrt(d)) V through attention.output,
    from attention.query, .key, .value, .output (nn.Linear) and .heads, as vivit.Attention."""
    attention = small_vivit().blocks[0].attention
    generator = torch.Generator().manual_seed(6)
    with torch.no_grad():
        cases = [(torch.randn(2, 9 + k, 16, generator=generator), attention) for k in range(3)]
        return compare(student, lambda x, module: module(x), cases, "multi-head attention", 1e-5)


def check_pooled_steps(student: Callable) -> str:
    """03: student(hidden (B, 1 + N, D), grid (steps, rows, columns)) -> (B, steps, D): CLS dropped, space
    mean-pooled, as ViViT.pooled_steps."""
    vivit = small_vivit()
    generator = torch.Generator().manual_seed(7)
    with torch.no_grad():
        cases = [(torch.randn(2, 4, 3, 32, 32, generator=generator),) for _ in range(3)]
        return compare(lambda clip: student(vivit(clip), vivit.config.grid), vivit.pooled_steps, cases,
                       "pooled tubelet steps", 1e-5)


def check_pooling(student: Callable) -> str:
    """04: student(latent (B, C, S)) -> (B, 2C): the mean over time, then the (biased) std, as DualAE.pool."""
    from .dualae import DualAE, DualAEConfig
    small = DualAE(DualAEConfig(width=8, video_width=8, latent_dim=8, video_dim=8, style_token_dim=8))
    generator = torch.Generator().manual_seed(2)
    cases = [(torch.randn(3, 8, 5 + k, generator=generator) * (1 + k),) for k in range(4)]
    return compare(student, small.pool, cases, "mean+std pooling", 1e-5)


def check_modulate(student: Callable) -> str:
    """05: student(x, shift, scale) -> the adaLN modulation, as adaln.modulate."""
    from .adaln import modulate
    generator = torch.Generator().manual_seed(3)
    cases = [tuple(torch.randn(6, 16, generator=generator) for _ in range(3)) for _ in range(4)]
    return compare(student, modulate, cases, "adaLN modulation", 1e-6)


def check_q_sample(student: Callable) -> str:
    """05: student(x0 (N, C), alpha_bar (N, 1), noise (N, C)) -> x_t, as GaussianDiffusion.q_sample."""
    from .diffusion import GaussianDiffusion
    diffusion = GaussianDiffusion()
    generator = torch.Generator().manual_seed(4)
    cases = []
    for _ in range(4):
        index = torch.randint(0, len(diffusion), (8,), generator=generator)
        cases.append((torch.randn(8, 4, generator=generator), index, torch.randn(8, 4, generator=generator)))
    alpha_bar = lambda index: diffusion.alpha_bar[index][:, None]
    return compare(lambda x0, index, noise: student(x0, alpha_bar(index), noise), diffusion.q_sample, cases,
                   "the forward process q(x_t | x_0)", 1e-6)


def check_style_weights(student: Callable) -> str:
    """05: student(content_blocks, style_blocks) -> each style block's weight w, as adaln.style_weights."""
    from .adaln import style_weights
    cases = [(content, style) for content in (1, 2, 4, 7) for style in (1, 2, 3, 5)]
    return compare(student, style_weights, cases, "the block-wise style weights", 1e-9)


def check_masked_after(student: Callable) -> str:
    """06: student(length, iterations) -> the tokens still masked after each iteration, round(cos(π/2 · k/n) · L)
    for k = 1..n with the last forced to 0, as mar.masked_after."""
    from .mar import masked_after
    cases = [(length, iterations) for length in (1, 7, 50) for iterations in (1, 4, 18)]
    return compare(student, masked_after, cases, "the unmasking schedule", 0)


def check_predict_x0(student: Callable) -> str:
    """07: student(x_t (N, C), alpha_bar (N, 1), epsilon (N, C)) -> the one-step x̂_0 of the cycle, as
    GaussianDiffusion.predict_x0."""
    from .diffusion import GaussianDiffusion
    diffusion = GaussianDiffusion()
    generator = torch.Generator().manual_seed(10)
    cases = []
    for _ in range(4):
        index = torch.randint(0, len(diffusion) // 2, (8,), generator=generator)  # ᾱ well above 0: x̂_0 stays finite
        cases.append((torch.randn(8, 4, generator=generator), index, torch.randn(8, 4, generator=generator)))
    alpha_bar = lambda index: diffusion.alpha_bar[index][:, None]
    return compare(lambda x_t, index, epsilon: student(x_t, alpha_bar(index), epsilon), diffusion.predict_x0, cases,
                   "the one-step x̂_0", 1e-6)


def check_condition_dropout(student: Callable) -> str:
    """07: student(u (B, 1) uniform draws) -> (keep_text, keep_style) (B, 1) floats, dropping both for
    u < 0.05, the text for the next 0.10 and the style for the next 0.10, as cross_batch.condition_dropout."""
    from .cross_batch import condition_dropout
    from .vista_training import Stage2Config
    config = Stage2Config()
    cases = [(seed,) for seed in range(4)]
    draws = lambda seed: torch.rand(512, 1, generator=torch.Generator().manual_seed(seed))  # what the package draws

    def reference(seed):
        return torch.cat(condition_dropout(config, 512, "cpu", torch.Generator().manual_seed(seed)), dim=1)
    return compare(lambda seed: torch.cat(student(draws(seed)), dim=1), reference, cases, "the condition dropout", 0)


def check_guidance(student: Callable) -> str:
    """08: student(epsilon {(text on, style on): (N, C)}, guidance) -> the blended ε of 2-way and additive
    3-way, as guidance.combine."""
    from .guidance import BRANCHES, Guidance, combine
    generator = torch.Generator().manual_seed(11)
    cases = []
    for guidance in (Guidance("2way", 4.5), Guidance("2way", 1.0), Guidance("3way", 4.5, 2.0), Guidance("3way", 2.0, 5.0)):
        cases.append(({branch: torch.randn(6, 4, generator=generator) for branch in BRANCHES[guidance.mode]}, guidance))
    return compare(student, lambda epsilon, guidance: combine(guidance, epsilon), cases, "the guided ε", 1e-6)


def check_fid(student: Callable) -> str:
    """09: student(generated (N, D), real (M, D)) -> FID, as metrics.fid (unbiased covariances)."""
    from .metrics import fid
    rng = np.random.default_rng(8)
    cases = [(rng.normal(k * 0.3, 1 + 0.2 * k, (300, 6)) @ rng.normal(0, 1, (6, 6)), rng.normal(0, 1, (400, 6)))
             for k in range(4)]
    return compare(student, fid, cases, "FID", 1e-6)


def check_mean_interval(student: Callable) -> str:
    """09: student(values) -> (mean, half-width of the 95% interval from Student's t), as metrics.mean_interval."""
    from .metrics import mean_interval
    rng = np.random.default_rng(9)
    cases = [(rng.normal(0.5, 0.1, count),) for count in (2, 3, 5, 10)]
    return compare(student, mean_interval, cases, "the Student's t interval", 1e-9)


def check_resample(student: Callable) -> str:
    """11: student(frames, times, fps) -> for each output time, the frame nearest to it, as video_file.resample."""
    from .video_file import resample
    generator = np.random.default_rng(0)
    cases = []
    for rate in (7.0, 24.0, 30000 / 1001, 60.0):
        count = int(generator.integers(10, 80))
        times = np.cumsum(np.r_[0.0, generator.uniform(0.6, 1.4, count - 1) / rate])   # a variable frame rate
        frames = np.arange(count, dtype=np.uint8)[:, None, None, None] * np.ones((1, 2, 2, 3), np.uint8)  # frame k holds k
        cases.append((frames, times, 10.0))
    return compare(student, resample, cases, "resample")


def check_lora_merge(student: Callable) -> str:
    """10: student(weight W (d_out, d_in), down A (r, d_in), up B (d_out, r), alpha) -> W + (α / r) B A,
    as LoRALinear.merged()."""
    from .baselines.lora_mdm import LoRALinear
    generator = torch.Generator().manual_seed(12)
    cases = []
    for d_in, d_out, rank, alpha in ((8, 8, 2, 4.0), (16, 12, 5, 5.0), (6, 10, 1, 3.0), (32, 32, 5, 10.0)):
        cases.append((torch.randn(d_out, d_in, generator=generator), torch.randn(rank, d_in, generator=generator),
                      torch.randn(d_out, rank, generator=generator), alpha))   # B drawn, not 0: a trained adapter

    def reference(weight, down, up, alpha):
        with torch.random.fork_rng(devices=[]):  # the layers' own initialisation must not move the notebook's RNG
            layer = LoRALinear(torch.nn.Linear(weight.shape[1], weight.shape[0]), down.shape[0], alpha)
        with torch.no_grad():
            layer.base.weight.copy_(weight), layer.down.weight.copy_(down), layer.up.weight.copy_(up)
        return layer.merged().weight
    return compare(student, reference, cases, "the merged weight", 1e-6)


def check_branch_weights(student: Callable) -> str:
    """10: student(guidance) -> {(text on, style on): weight} for every guidance form, as guidance.branch_weights
    (a branch the form does not evaluate has weight 0)."""
    from .guidance import BRANCHES, NULL, STYLE_ONLY, TEXT_AND_STYLE, TEXT_ONLY, Guidance, branch_weights
    every_branch = (TEXT_AND_STYLE, TEXT_ONLY, STYLE_ONLY, NULL)
    rng = np.random.default_rng(13)
    cases = [(Guidance(mode, *map(float, np.round(rng.uniform(0.5, 8.0, 2), 2))),) for mode in BRANCHES for _ in range(2)]

    def as_vector(weights: Callable):
        return lambda guidance: [float(weights(guidance).get(branch, 0.0)) for branch in every_branch]
    return compare(as_vector(student), as_vector(branch_weights), cases, "the branch weights", 1e-9)


# -------------------------------------------------------------------------------------------------
# A student's copy of a notebook
# -------------------------------------------------------------------------------------------------

def student_source(source: str) -> str:
    """A solution cell's source with its reference solution replaced by the stub, at its indentation."""
    lines = source.splitlines()
    marked = [number for number, line in enumerate(lines) if line.strip() == SOLUTION_MARKER]
    if len(marked) != 1:
        raise ValueError(f"a solution cell holds the line {SOLUTION_MARKER!r} exactly once, found {len(marked)}:\n{source}")
    marker = lines[marked[0]]
    return "\n".join(lines[: marked[0]] + [marker[: len(marker) - len(marker.lstrip())] + STUDENT_STUB]) + "\n"


def student_copy(notebook: str | Path, out: str | Path) -> dict:
    """Write `notebook` with its solutions hidden (see the module's docstring); returns what it changed."""
    try:
        content = json.loads(Path(notebook).read_text())
        cells = content["cells"]
    except (OSError, ValueError, KeyError) as error:
        raise ValueError(f"{notebook} is not a readable notebook ({error}); give the path of an .ipynb file") from error
    kept, solutions, answers = [], 0, 0
    for cell in cells:
        tags = cell.get("metadata", {}).get("tags", [])
        if "answer" in tags:
            answers += 1
            continue
        if cell["cell_type"] == "code":
            if "solution" in tags:
                cell["source"] = student_source("".join(cell["source"])).splitlines(keepends=True)
                solutions += 1
            cell["outputs"], cell["execution_count"] = [], None
        kept.append(cell)
    content["cells"] = kept
    atomic_write_text(out, json.dumps(content, indent=1, ensure_ascii=False) + "\n")
    return {"solutions_hidden": solutions, "answers_removed": answers, "out": str(out)}
