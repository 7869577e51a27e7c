"""The evaluation networks: they learn on toy data, round-trip through their cache, refuse a mismatch."""

import numpy as np
import pytest
import torch

from minivista.evaluators import (EvaluatorConfig, StyleEvaluator, TextMotionEvaluator, classify_styles, embed_motions,
                                  load_evaluator, pad, save_evaluator, train_style_evaluator, train_text_motion)
from minivista.metrics import r_precision
from minivista.style_feature_classifier import StyleClassifier, StyleClassifierConfig

CONFIG = EvaluatorConfig(text_dim=8, width=16, embed_dim=16, num_styles=3, steps=120, batch=32, lr=3e-3)


def toy(count=90, seed=0):
    """Motions whose class shows in one feature dim; texts that name the class."""
    rng = np.random.default_rng(seed)
    labels = [k % 3 for k in range(count)]
    motions = [(rng.standard_normal((int(rng.integers(20, 40)), 67)) * 0.3 + 2.0 * np.eye(67)[y]).astype(np.float32)
               for y in labels]
    texts = [np.eye(8, dtype=np.float32)[[y]] for y in labels]
    return motions, texts, labels


def test_padding_does_not_change_a_motion_embedding():
    torch.manual_seed(0)
    model = TextMotionEvaluator(CONFIG).eval()
    motions, _, _ = toy(4)
    alone = embed_motions(model, motions[:1])
    together = embed_motions(model, [motions[0], np.zeros((80, 67), np.float32)])[:1]
    assert np.allclose(alone, together, atol=1e-5)
    batch, lengths = pad(motions)
    assert batch.shape[1] == max(len(m) for m in motions) and lengths.tolist() == [len(m) for m in motions]


def test_evaluators_learn_toy_data_and_round_trip(tmp_path):
    motions, texts, labels = toy()
    text_motion = train_text_motion(motions, texts, CONFIG)
    motion_embedding = embed_motions(text_motion, motions)
    text_embedding = text_motion.embed_text(torch.from_numpy(np.concatenate(texts))).numpy()
    assert r_precision(text_embedding, motion_embedding, group=3, top_k=1)[0] > 0.9   # chance 1/3
    style = train_style_evaluator(motions, labels, CONFIG)
    assert np.mean(classify_styles(style, motions) == np.array(labels)) > 0.9
    save_evaluator(tmp_path / "style.pt", style, "style", {"test_top1": 1.0})
    again, report = load_evaluator(tmp_path / "style.pt", "style")
    assert report == {"test_top1": 1.0}
    assert np.array_equal(classify_styles(again, motions), classify_styles(style, motions))
    with pytest.raises(ValueError, match="not a text_motion"):
        load_evaluator(tmp_path / "style.pt", "text_motion")


def test_the_sra_classifier_is_not_the_training_classifier():
    evaluator = StyleEvaluator(CONFIG)
    training = StyleClassifier(StyleClassifierConfig(num_styles=3))
    assert not any(isinstance(m, torch.nn.Conv1d) for m in evaluator.modules())
    assert any(isinstance(m, torch.nn.GRU) for m in evaluator.modules())
    assert not any(isinstance(m, torch.nn.GRU) for m in training.modules())
