"""The unit store (unit_store.py): a sampled unit is scored once, read back as it was scored, and
sampled again whenever anything it depends on changes; and reproduce's sample_job goes through it."""

import json
import math

import numpy as np
import pytest
import torch

from minivista.unit_store import setting_digest, source_digest, stored_scores, weights_digest


def _scores():
    return {"fid": np.float32(0.123456789), "r_precision": np.array([0.25, 0.5, 0.75]), "mm_dist": float("nan"),
            "sra": {"top1": np.float64(0.8), "per_style": {"Old": {"count": np.int64(3), "top1": 1.0}}}}


def _never():
    raise AssertionError("made again, though stored")


def test_a_unit_is_made_once_and_read_back_exactly_as_it_was_made(tmp_path):
    made = stored_scores(tmp_path, "sample VISTA 2way 4.5 styled #0", {"weights": "a"}, _scores)
    again = stored_scores(tmp_path, "sample VISTA 2way 4.5 styled #0", {"weights": "a"}, _never)
    # plain JSON numbers either way, so a resumed reproduction averages the same numbers as a fresh one
    assert type(made["fid"]) is float and made["fid"] == float(np.float32(0.123456789)) == again["fid"]
    assert made["r_precision"] == again["r_precision"] == [0.25, 0.5, 0.75]
    assert made["sra"] == again["sra"] and type(again["sra"]["per_style"]["Old"]["count"]) is int
    assert math.isnan(made["mm_dist"]) and math.isnan(again["mm_dist"])  # not measured stays not measured
    assert len(list(tmp_path.iterdir())) == 1


def test_anything_it_depends_on_changed_makes_the_unit_again(tmp_path):
    calls = []

    def make():
        calls.append(1)
        return {"fid": float(len(calls))}
    first = stored_scores(tmp_path, "unit", {"weights": "a", "threads": 1}, make)
    assert stored_scores(tmp_path, "unit", {"weights": "b", "threads": 1}, make) == {"fid": 2.0}
    assert stored_scores(tmp_path, "unit", {"weights": "a", "threads": 2}, make) == {"fid": 3.0}
    assert stored_scores(tmp_path, "unit", {"weights": "a", "threads": 1}, make) == first == {"fid": 1.0} and len(calls) == 3


def test_a_unit_that_fails_leaves_no_file_and_a_corrupt_or_foreign_one_is_refused(tmp_path):
    def fails():
        raise RuntimeError("killed while sampling")
    with pytest.raises(RuntimeError):
        stored_scores(tmp_path, "unit", {"weights": "a"}, fails)
    assert list(tmp_path.iterdir()) == []  # nothing half made is left to be read back
    stored_scores(tmp_path, "unit", {"weights": "a"}, lambda: {"fid": 1.0})
    (path,) = tmp_path.iterdir()
    path.write_text(path.read_text()[:20])  # as if cut short by a full disk
    with pytest.raises(ValueError, match="not a stored sampling unit.*delete it"):
        stored_scores(tmp_path, "unit", {"weights": "a"}, _never)
    path.write_text(json.dumps({"unit": "another unit", "scores": {}}))
    with pytest.raises(ValueError, match="holds 'another unit'.*delete it"):
        stored_scores(tmp_path, "unit", {"weights": "a"}, _never)


def test_weights_digest_names_the_bytes_of_every_weight():
    torch.manual_seed(0)
    model, copy = torch.nn.Linear(4, 3), torch.nn.Linear(4, 3)
    copy.load_state_dict(model.state_dict())
    assert weights_digest(model) == weights_digest(copy)  # a saved and reloaded model is the same model
    with torch.no_grad():
        copy.weight[1, 2] += 1e-6
    assert weights_digest(model) != weights_digest(copy)
    other = torch.nn.Linear(4, 3)
    assert weights_digest(model, other) != weights_digest(other, model)  # which module is which matters


def test_source_digest_moves_with_one_byte_of_python_only(tmp_path):
    package = tmp_path / "minivista"
    (package / "sub").mkdir(parents=True)
    (package / "metrics.py").write_text("SCALE = 1.0\n")
    (package / "sub" / "fid.py").write_text("def fid(): pass\n")
    before = source_digest([package])
    (package / "notes.txt").write_text("not code")
    assert source_digest([package]) == before
    (package / "metrics.py").write_text("SCALE = 1.5\n")
    assert source_digest([package]) != before
    assert len(source_digest()) == 64  # the installed packages are found


class _Encoder:
    def encode(self, captions):
        return torch.tensor([[float(len(c)), float(c.count("a"))] for c in captions])


def _setting(**changes):
    from minivista.evaluation_protocol import Setting
    from minivista.sampling import StyleReference
    values = dict(texts=["a man walks", "a person waves"], frames=[16, 20],
                  references=[StyleReference("Old", "s1", np.ones((2, 3, 4), np.float32)), None],
                  style_labels=np.array([3, 5]), real_motions=[np.zeros((16, 67), np.float32), np.ones((20, 67), np.float32)],
                  truth_joints=None, prompt_motions=[np.zeros((16, 67), np.float32)])
    values.update(changes)
    return Setting(**values)


def test_setting_digest_names_the_prompts_references_and_truths():
    encoder, base = _Encoder(), setting_digest(_setting(), _Encoder())
    assert setting_digest(_setting(), encoder) == base
    moved = _setting()
    moved.real_motions[1][5, 7] = 0.5
    assert setting_digest(moved, encoder) != base
    assert setting_digest(_setting(texts=["a man runs", "a person waves"]), encoder) != base
    assert setting_digest(_setting(style_labels=np.array([3, 4])), encoder) != base
    other = _setting()
    other.references[0].video_features[0, 0, 0] = 2.0
    assert setting_digest(other, encoder) != base


def test_sample_job_reads_a_unit_back_until_its_model_changes(monkeypatch, tmp_path):
    from minivista import reproduce
    from minivista.config import get_scale
    from minivista.evaluation_protocol import Evaluators
    from minivista.guidance import Guidance
    monkeypatch.setenv("MINIVISTA_ARTIFACTS", str(tmp_path))
    monkeypatch.setattr(reproduce, "_CACHE", {})
    torch.manual_seed(0)
    weights = {"model": torch.nn.Linear(2, 2)}
    sampled = []
    monkeypatch.setattr(reproduce, "data_and_settings", lambda scale, run, device: ("data", {"styled": _setting()}))
    monkeypatch.setattr(reproduce, "load_vista", lambda path, device: weights["model"])
    evaluators = Evaluators(torch.nn.Linear(2, 1), torch.nn.Linear(2, 3), {})
    monkeypatch.setattr(reproduce, "process_evaluators", lambda scale, device: evaluators)
    monkeypatch.setattr(reproduce, "process_text_encoder", lambda scale: _Encoder())
    monkeypatch.setattr(reproduce, "sample_setting", lambda model, setting, guidance, *rest: sampled.append(rest[-1]) or
                        {"fid": float(model.weight.detach().sum())})
    scale, unit = get_scale("ci"), ("VISTA", Guidance("2way", 4.5), "styled", 0)
    first = reproduce.sample_job(scale, unit, "cpu")
    monkeypatch.setattr(reproduce, "_CACHE", {})  # a fresh worker process, as after an interrupted reproduction
    assert reproduce.sample_job(scale, unit, "cpu") == first and sampled == [0]
    reproduce.sample_job(scale, ("VISTA", Guidance("2way", 4.5), "styled", 1), "cpu")
    assert sampled == [0, 1], "another seed is another unit"
    monkeypatch.setattr(reproduce, "_CACHE", {})
    weights["model"] = torch.nn.Linear(2, 2)  # the run trained again
    assert reproduce.sample_job(scale, unit, "cpu") != first and sampled == [0, 1, 0]
    assert len(list((tmp_path / "ci-seed0" / "sampled-units").iterdir())) == 3
    monkeypatch.setattr(reproduce, "_CACHE", {})
    evaluators.style.bias.data += 1  # evaluators trained again score another way
    reproduce.sample_job(scale, unit, "cpu")
    assert sampled == [0, 1, 0, 0]
