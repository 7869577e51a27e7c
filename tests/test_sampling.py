"""The user-facing sampling path: clear errors for bad requests, style references, the CLI's checks."""

import numpy as np
import pytest
import torch
from helpers import trained_like

from minivista.__main__ import main
from minivista.config import get_scale
from minivista.data import transfer_pairs
from minivista.guidance import Guidance
from minivista.metrics import mpjpe
from minivista.pipeline import trained_vista
from minivista.sampling import (check_request, generate_features, pick_reference, read_style_video, reference_clips,
                                style_from_frames)
from minivista.vivit import ViViT
from minivista.vista_training import load_vista
from minivista.style_feature_classifier import StyleClassifierConfig, accuracy, load_style_classifier, train_style_classifier
from minivista.text import HashEncoder
from minivista.training import TrainConfig, Trainer


def test_check_request_rejects_empty_prompts_and_bad_lengths():
    assert check_request(["a person walks"], [40, 120]) == [10, 30]
    with pytest.raises(ValueError, match="non-empty"):
        check_request(["   "], [40])
    with pytest.raises(ValueError, match="non-empty"):
        check_request([], [])
    for frames in (36, 200, 42):
        with pytest.raises(ValueError, match="out of range"):
            check_request(["a person walks"], [frames])


def test_unknown_style_names_the_known_ones(ci_world):
    clips = reference_clips(ci_world)
    from data_synth.world import STYLE_NAMES
    assert set(clips) == set(STYLE_NAMES)                  # every style has a reference, held out or not
    test_ids = (ci_world / "style" / "test.txt").read_text().split()
    assert all(ids[0] in test_ids for name, ids in clips.items() if any(i in test_ids for i in ids))  # held-out first
    assert pick_reference("Aeroplane", clips, 1) == clips["Aeroplane"][1 % len(clips["Aeroplane"])]
    with pytest.raises(ValueError, match="unknown style 'Zombie'; known styles: .*Aeroplane"):
        pick_reference("Zombie", clips)


def test_style_videos_of_the_wrong_size_or_shape_are_refused(tmp_path):
    backbone = ViViT("tiny")  # the ci scale's backbone: 64x64 frames
    small = tmp_path / "small.npy"
    np.save(small, np.zeros((16, 32, 32, 3), np.uint8))
    with pytest.raises(ValueError, match="32x32 frames; the frozen ViViT reads 64x64: give a video file"):
        style_from_frames("small", read_style_video(small), backbone)
    flat = tmp_path / "flat.npy"
    np.save(flat, np.zeros((16, 64, 64), np.uint8))
    with pytest.raises(ValueError, match="expected \\(T, H, W, 3\\)"):
        read_style_video(flat)
    floats = tmp_path / "floats.npy"
    np.save(floats, np.zeros((16, 64, 64, 3), np.float32))
    with pytest.raises(ValueError, match="uint8"):
        style_from_frames("floats", read_style_video(floats), backbone)
    with pytest.raises(FileNotFoundError):
        read_style_video(tmp_path / "missing.npy")
    one_view = tmp_path / "one.npy"
    np.save(one_view, np.zeros((16, 64, 64, 3), np.uint8))
    assert read_style_video(one_view).shape == (2, 16, 64, 64, 3)   # one view stands in for both


def test_missing_or_foreign_checkpoints_get_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="python -m minivista train"):
        trained_vista(get_scale("ci", 0), tmp_path / "none.pt", "cpu")
    stage1_like = Trainer(torch.nn.Linear(2, 2), TrainConfig(steps=1), tmp_path / "dualae.pt", run_config={"stage1": {}})
    stage1_like.save()
    with pytest.raises(ValueError, match="not a VISTA checkpoint"):
        load_vista(tmp_path / "dualae.pt")
    (tmp_path / "corrupt.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="corrupt"):
        load_vista(tmp_path / "corrupt.pt")


def test_sample_command_needs_exactly_one_style_reference():
    with pytest.raises(SystemExit):
        main(["sample", "--text", "a person walks"])
    with pytest.raises(SystemExit):
        main(["sample", "--text", "a person walks", "--style", "Robot", "--style-video", "x.npy"])


def test_the_cli_checks_its_numbers_and_the_request_before_it_loads_a_model(tmp_path, capsys):
    missing = str(tmp_path / "none.pt")  # were a model loaded first, these would fail on the missing checkpoint
    for flag, value in (("--s-text", "nan"), ("--s-style", "-1"), ("--temperature", "0"), ("--s-text", "four")):
        with pytest.raises(SystemExit):
            main(["sample", "--text", "a person walks", "--style", "Robot", flag, value, "--checkpoint", missing])
        assert flag in capsys.readouterr().err
    with pytest.raises(ValueError, match="length 50 frames"):
        main(["sample", "--text", "a person walks", "--style", "Robot", "--length", "50", "--checkpoint", missing])
    with pytest.raises(ValueError, match=".gif or .png"):
        main(["sample", "--text", "a person walks", "--style", "Robot", "--out", str(tmp_path / "walk.mp4"), "--checkpoint", missing])
    corrupt = tmp_path / "clip.mp4"
    corrupt.write_bytes(b"not a video")
    with pytest.raises(ValueError, match="clip.mp4 cannot be read"):
        main(["sample", "--text", "a person walks", "--style-video", str(corrupt), "--checkpoint", missing])
    with pytest.raises(SystemExit):
        main(["reproduce", "--workers", "0"])


def test_training_style_classifier_learns_and_round_trips(tmp_path):
    rng = np.random.default_rng(0)
    motions = [rng.standard_normal((60, 67)).astype(np.float32) + 2.0 * (k % 3) * np.eye(67, dtype=np.float32)[k % 3]
               for k in range(60)]
    labels = [k % 3 for k in range(60)]
    config = StyleClassifierConfig(num_styles=3, width=16, steps=60, batch=16, crop_frames=40)
    model = train_style_classifier(motions, labels, config, tmp_path / "cls.pt")
    assert accuracy(model, motions, labels) > 0.9
    again = load_style_classifier(tmp_path / "cls.pt")
    x = torch.from_numpy(motions[0])[None]
    assert torch.equal(model(x), again(x))
    features = model.features(x)
    assert torch.allclose(features.norm(dim=-1), torch.tensor([16 ** 0.5]))   # MSE of features ~ 2(1 - cos)
    assert not any(p.requires_grad for p in again.parameters())


def test_transfer_pairs_share_content_and_differ_in_style(ci_world):
    from data_synth.world import STYLE_NAMES
    dataset, pairs = transfer_pairs(ci_world / "transfer", "test", tuple(STYLE_NAMES))
    assert pairs and all(source.style == "neutral" and truth.style != "neutral" for source, truth in pairs)
    assert all(truth.meta["source_id"] == source.id and truth.meta["action"] == source.meta["action"] for source, truth in pairs)


def test_mpjpe_known_answers():
    rng = np.random.default_rng(0)
    motion = rng.standard_normal((30, 22, 3))
    shifted = motion + np.array([0.3, 0.0, 0.4])             # the whole body moved 0.5 m
    assert mpjpe(motion, motion) == 0.0
    assert mpjpe(shifted, motion) < 1e-12                     # pelvis aligned: a translation is no pose error
    assert abs(mpjpe(shifted, motion, align_pelvis=False) - 0.5) < 1e-12
    assert mpjpe(motion[:20], shifted) < 1e-12                # compared over the shorter length
    with pytest.raises(ValueError, match="motions must"):
        mpjpe(motion[:, :5], motion)


@pytest.mark.parametrize("guidance", [Guidance("2way", 4.5), Guidance("3way", 4.5, 2.0)])
def test_sampling_is_reproducible_for_a_seed_and_has_the_asked_lengths(guidance):
    model = trained_like()
    text, style = torch.randn(2, 12), torch.randn(2, 24)
    run = [model.generate(text, style, [5, 9], guidance, generator=torch.Generator().manual_seed(s)) for s in (3, 3, 4)]
    assert [m.shape for m in run[0]] == [(20, 67), (36, 67)]
    assert all(torch.equal(a, b) for a, b in zip(run[0], run[1]))
    assert not torch.equal(run[0][1], run[2][1])


def test_without_a_style_3way_samples_what_2way_samples():
    """Why evaluation samples base (no style) as 2-way whatever the guidance, and reproduce lets its
    2-way and 3-way rows share those samples: with the null style, 3-way's style term is zero."""
    from minivista.evaluation_protocol import setting_guidance
    model = trained_like()
    text, null_style = torch.randn(2, 12), torch.zeros(2, 24)
    two, three = (model.generate(text, null_style, [5, 9], guidance, generator=torch.Generator().manual_seed(3))
                  for guidance in (Guidance("2way", 4.5), Guidance("3way", 4.5, 2.0)))
    assert all(torch.allclose(a, b, atol=1e-5) for a, b in zip(two, three))
    styled = model.generate(text, torch.randn(2, 24), [5, 9], Guidance("3way", 4.5, 2.0), generator=torch.Generator().manual_seed(3))
    assert not torch.allclose(styled[0], three[0], atol=1e-3)  # with a style the two differ: the check above can fail
    assert setting_guidance("base", Guidance("3way", 4.5, 2.0)) == Guidance("2way", 4.5)
    assert setting_guidance("styled", Guidance("3way", 4.5, 2.0)) == Guidance("3way", 4.5, 2.0)


def test_generated_features_are_float32_under_bf16_autocast():
    """Evaluation samples in bf16 autocast; the evaluators and metrics read float32 motions."""
    model = trained_like()
    encoder = HashEncoder(dim=12)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        features = generate_features(model, encoder, ["walk forward", "turn left"], [None, None], [40, 60], Guidance(), seed=0)
    assert [f.dtype for f in features] == [torch.float32] * 2 and [f.shape for f in features] == [(40, 67), (60, 67)]


def test_sampling_rejects_lengths_out_of_range():
    model = trained_like()
    with pytest.raises(ValueError, match="lengths must be"):
        model.sample_tokens(torch.randn(1, 12), torch.zeros(1, 24), [21], Guidance())
    with pytest.raises(ValueError, match="lengths must be"):
        model.sample_tokens(torch.randn(1, 12), torch.zeros(1, 24), [0], Guidance())
