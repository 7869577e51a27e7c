import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from einops import rearrange

from minivista import exercises
from minivista.adaln import modulate, style_weights
from minivista.exercises import SOLUTION_MARKER, STUDENT_STUB, ExerciseMismatch, student_copy
from minivista.guidance import branch_weights
from minivista.metrics import fid, mean_interval
from minivista.motion import FEATURE_GROUPS
from minivista.skeleton import forward_kinematics
from minivista.video_file import resample

NOTEBOOKS = sorted(Path(__file__).parents[1].glob("notebooks/*.ipynb"))


def group_std(frames):
    per_dim = frames.std(axis=0)
    return np.concatenate([np.full(stop - start, per_dim[start:stop].mean()) for start, stop in FEATURE_GROUPS])


def attention_by_hand(x, attention, scale=0.5):
    q, k, v = (rearrange(f(x), "b n (h d) -> b h n d", h=attention.heads) for f in (attention.query, attention.key, attention.value))
    weights = torch.softmax(q @ k.transpose(-1, -2) / q.shape[-1] ** scale, dim=-1)
    return attention.output(rearrange(weights @ v, "b h n d -> b n (h d)"))


def pooled_steps(hidden, grid, cls=1):
    return rearrange(hidden[:, cls:], "b (t s) d -> b t s d", t=grid[0]).mean(dim=2)


def dropout_by_hand(u, cumulative=True):
    both, text, style = 0.05, 0.10, 0.10
    text_end = both + text if cumulative else text
    style_end = text_end + style if cumulative else style
    keep_text = ~((u < both) | ((u >= both) & (u < text_end)))
    keep_style = ~((u < both) | ((u >= text_end) & (u < style_end)))
    return keep_text.float(), keep_style.float()


def guided_by_hand(epsilon, guidance, base=True):
    null = epsilon[(False, False)]
    start = null if base else 0
    if guidance.mode == "2way":
        return start + guidance.s_text * (epsilon[(True, True)] - null)
    return start + guidance.s_text * (epsilon[(True, False)] - null) + guidance.s_style * (epsilon[(False, True)] - null)


def text_first_as_additive(guidance):  # SMooDi's form read as if the style term were measured without the text
    return branch_weights(replace(guidance, mode="3way") if guidance.mode == "3way-text-first" else guidance)


def test_each_check_accepts_a_right_answer_and_refuses_a_wrong_one():
    right_and_wrong = [
        (exercises.check_forward_kinematics, forward_kinematics, lambda rotations, root: forward_kinematics(-rotations, root)),
        (exercises.check_group_std, group_std, lambda frames: frames.std(axis=0)),           # per dim, not per group
        (exercises.check_attention, attention_by_hand, lambda x, attention: attention_by_hand(x, attention, scale=1.0)),  # 1/d
        (exercises.check_pooled_steps, pooled_steps, lambda hidden, grid: pooled_steps(hidden, grid, cls=0)),  # CLS kept
        (exercises.check_pooling, lambda latent: torch.cat([latent.mean(-1), latent.std(-1, unbiased=False)], -1),
         lambda latent: torch.cat([latent.mean(-1), latent.std(-1)], -1)),                  # the unbiased std
        (exercises.check_modulate, modulate, lambda x, shift, scale: x * scale + shift),     # no 1 + scale
        (exercises.check_q_sample, lambda x0, alpha_bar, noise: alpha_bar.sqrt() * x0 + (1 - alpha_bar).sqrt() * noise,
         lambda x0, alpha_bar, noise: alpha_bar * x0 + (1 - alpha_bar) * noise),             # variances, not their roots
        (exercises.check_style_weights, style_weights, lambda content, style: [1.0] * style),
        (exercises.check_masked_after, lambda length, iterations: [round(math.cos(math.pi / 2 * k / iterations) * length)
                                                                    for k in range(1, iterations)] + [0],
         lambda length, iterations: [round(math.cos(math.pi / 2 * k / iterations) * length) for k in range(iterations)]),  # k from 0
        (exercises.check_predict_x0, lambda x_t, alpha_bar, eps: (x_t - (1 - alpha_bar).sqrt() * eps) / alpha_bar.sqrt(),
         lambda x_t, alpha_bar, eps: (x_t - (1 - alpha_bar) * eps) / alpha_bar),           # variances, not their roots
        (exercises.check_condition_dropout, dropout_by_hand,
         lambda u: dropout_by_hand(u, cumulative=False)),                                   # thresholds not stacked
        (exercises.check_guidance, guided_by_hand, lambda epsilon, guidance: guided_by_hand(epsilon, guidance, base=False)),
        (exercises.check_fid, fid, lambda generated, real: float(((generated.mean(0) - real.mean(0)) ** 2).sum())),  # means only
        (exercises.check_mean_interval, mean_interval,
         lambda values: (np.mean(values), 1.96 * np.std(values, ddof=1) / np.sqrt(len(values)))),  # the normal's 1.96
        (exercises.check_lora_merge, lambda weight, down, up, alpha: weight + alpha / down.shape[0] * up @ down,
         lambda weight, down, up, alpha: weight + up @ down),                                 # the scale α / r left out
        (exercises.check_branch_weights, branch_weights, text_first_as_additive),
        (exercises.check_resample, resample,
         lambda frames, times, fps: resample(frames, np.arange(len(times)) / (len(times) / times[-1]), fps)),  # a fixed rate
    ]
    for check, right, wrong in right_and_wrong:
        assert check(right).startswith("correct")
        with pytest.raises(ExerciseMismatch):
            check(wrong)


def test_a_check_says_which_input_broke_a_student_function_and_lets_a_stub_through():
    with pytest.raises(ExerciseMismatch, match="raised ZeroDivisionError.*input 0"):
        exercises.check_modulate(lambda x, shift, scale: 1 / 0)
    with pytest.raises(ExerciseMismatch, match="shape"):
        exercises.check_modulate(lambda x, shift, scale: x[:, :3])
    with pytest.raises(NotImplementedError):  # a student's unwritten stub says so, not "your function raised"
        exercises.check_modulate(lambda x, shift, scale: exec(STUDENT_STUB))


def test_a_student_copy_hides_solutions_and_answers_and_clears_outputs(tmp_path):
    solution = f'def twice(x):\n    """Double it."""\n    {SOLUTION_MARKER}\n    return 2 * x\n'
    notebook = {"cells": [
        {"cell_type": "markdown", "id": "q", "metadata": {}, "source": ["Predict: what is twice(2)?"]},
        {"cell_type": "markdown", "id": "a", "metadata": {"tags": ["answer"]}, "source": ["4"]},
        {"cell_type": "code", "id": "s", "metadata": {"tags": ["solution"]}, "source": solution.splitlines(keepends=True),
         "outputs": [{"output_type": "stream", "name": "stdout", "text": ["x"]}], "execution_count": 3},
        {"cell_type": "code", "id": "c", "metadata": {}, "source": ["twice(2)"], "outputs": [], "execution_count": 4}],
        "metadata": {}, "nbformat": 4, "nbformat_minor": 5}
    (tmp_path / "in.ipynb").write_text(json.dumps(notebook))
    report = student_copy(tmp_path / "in.ipynb", tmp_path / "out.ipynb")
    assert report["solutions_hidden"] == 1 and report["answers_removed"] == 1
    cells = json.loads((tmp_path / "out.ipynb").read_text())["cells"]
    assert [cell["id"] for cell in cells] == ["q", "s", "c"]
    stub = "".join(cells[1]["source"])
    assert "return 2 * x" not in stub and '"""Double it."""' in stub and all(not cell.get("outputs") for cell in cells)
    namespace = {}
    exec(stub, namespace)
    with pytest.raises(NotImplementedError):
        namespace["twice"](2)
    (tmp_path / "bad.ipynb").write_text("{not json")
    with pytest.raises(ValueError, match="not a readable notebook"):
        student_copy(tmp_path / "bad.ipynb", tmp_path / "x.ipynb")


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=lambda path: path.stem)
def test_every_solution_cell_of_the_notebooks_can_be_hidden(notebook, tmp_path):
    cells = json.loads(notebook.read_text())["cells"]
    solutions = [cell for cell in cells if "solution" in cell.get("metadata", {}).get("tags", [])]
    report = student_copy(notebook, tmp_path / notebook.name)
    assert report["solutions_hidden"] == len(solutions)
    for cell in json.loads((tmp_path / notebook.name).read_text())["cells"]:
        if "solution" in cell.get("metadata", {}).get("tags", []):
            assert STUDENT_STUB in "".join(cell["source"])
