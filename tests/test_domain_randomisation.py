"""Domain randomisation: the draws, the picture's offset and blur, the cached filmings, and Stage 1 reading them."""

from dataclasses import fields, replace

import numpy as np
import pytest
import torch
from helpers import STAGE1_CONFIG

from minivista.config import RenderConfig
from minivista.domain_randomisation import FILE_PATH, WILD, Ranges, random_shift, randomised_features, randomised_key
from minivista.domain_shift import Shift, film, moved_and_blurred, stage1_reading
from minivista.dualae import DualAE
from minivista.dualae_training import STAGE1_PRESETS, TrainingClip, crop_batch, run_name
from minivista.sampling import StyleReference
from minivista.vivit import PRESETS, ViViT


def test_draws_are_seeded_lie_in_their_ranges_and_vary():
    ranges = Ranges()
    draws = [random_shift(np.random.default_rng([3, k])) for k in range(200)]
    assert random_shift(np.random.default_rng([3, 0])) == draws[0]
    for name in ("camera_distance", "camera_height", "azimuth", "body_scale", "limb_radius", "light"):
        values = np.array([getattr(d, name) for d in draws])
        low, high = getattr(ranges, name)
        assert low <= values.min() and values.max() <= high and values.std() > 0.2 * (high - low) / np.sqrt(12)
    for name, share in (("clutter", ranges.clutter_share), ("blur", ranges.blur_share), ("occlusion", ranges.occlusion_share)):
        assert abs(np.mean([bool(getattr(d, name)) for d in draws]) - share) < 0.12, name
    assert all(d.clutter_seed != 0 for d in draws)                   # the study's texture is never a training one
    assert not any(d.single_view for d in draws)                     # one view is view dropout, per crop



def test_the_file_path_preset_keeps_the_renders_colours_and_draws_what_the_wild_one_draws_where_it_can():
    pairs = [(random_shift(np.random.default_rng([4, k]), WILD), random_shift(np.random.default_rng([4, k]), FILE_PATH))
             for k in range(100)]
    for wild, file_path in pairs:
        assert (file_path.body_color, file_path.background, file_path.clutter, file_path.occlusion, file_path.orbit) == (None, None, False, 0.0, 0.0)
        assert 4.2 <= file_path.camera_distance <= 5.0 and all(abs(o) <= 2.0 for o in file_path.offset)
        assert file_path.clutter_seed == wild.clutter_seed                  # the same random numbers, other ranges
        assert (file_path.camera_distance - 4.2) / 0.8 == pytest.approx((wild.camera_distance - 3.0) / 4.5)
        assert bool(file_path.blur) == bool(wild.blur)
    film_shift = Shift("none").render_config(RenderConfig())
    assert pairs[0][1].render_config(RenderConfig()).body_color == film_shift.body_color


def test_an_integer_offset_moves_the_frame_and_a_blur_keeps_its_mean():
    rng = np.random.default_rng(0)
    frames = rng.uniform(0, 255, (2, 3, 16, 16, 3)).astype(np.float32)
    moved = moved_and_blurred(frames, (2.0, -1.0), 0.0)                # 2 px right, 1 px up
    assert np.allclose(moved[..., 1:14, 2:, :], frames[..., 2:15, :-2, :], atol=1e-3)
    assert np.allclose(moved[..., :, :2, :], moved[..., :, 2:3, :], atol=1e-3)   # the border colour fills what comes in
    flat = np.full((1, 16, 16, 3), 77.0, np.float32)
    assert np.allclose(moved_and_blurred(flat, (0.0, 0.0), 1.0), 77.0, atol=1e-3)
    blurred = moved_and_blurred(frames, (0.0, 0.0), 1.0)
    assert np.abs(np.diff(blurred, axis=-2)).mean() < 0.5 * np.abs(np.diff(frames, axis=-2)).mean()


def test_a_randomised_filming_differs_from_the_training_render_and_keeps_its_size(ci_world):
    clip = np.load(sorted((ci_world / "style" / "new_joints").glob("*.npy"))[0])[:24]
    clean = film(clip, Shift("none"), RenderConfig())
    shifted = film(clip, random_shift(np.random.default_rng(1)), RenderConfig())
    assert shifted.shape == clean.shape and shifted.dtype == np.uint8
    assert np.abs(shifted.astype(int) - clean).mean() > 10


@pytest.fixture(scope="module")
def tiny_backbone():
    torch.manual_seed(0)
    return ViViT(PRESETS["tiny"]).eval().requires_grad_(False)


def test_filmings_are_cached_keyed_and_independent_of_the_other_clips(ci_world, tiny_backbone, tmp_path):
    ids = sorted(p.stem for p in (ci_world / "style" / "new_joints").glob("*.npy"))[:2]
    joints = ci_world / "style" / "new_joints"
    key = randomised_key("backbone", 2, 0)
    assert key != randomised_key("backbone", 3, 0) != randomised_key("backbone", 2, 1)
    assert key != randomised_key("backbone", 2, 0, replace(Ranges(), blur_share=0.0))
    both = randomised_features(tiny_backbone, ids, joints, RenderConfig(), 2, 0, tmp_path / "a.npz", key)
    frames = len(np.load(joints / f"{ids[0]}.npy"))
    assert both[ids[0]].shape == (2, 2, -(-frames // 4), tiny_backbone.config.width)
    assert not np.allclose(both[ids[0]][0], both[ids[0]][1])          # two draws, two filmings
    alone = randomised_features(tiny_backbone, ids[1:], joints, RenderConfig(), 2, 0, tmp_path / "b.npz", key)
    assert np.array_equal(alone[ids[1]], both[ids[1]])
    (tmp_path / "b.npz").unlink()
    again = randomised_features(tiny_backbone, ids, joints, RenderConfig(), 2, 0, tmp_path / "a.npz", key)  # from the cache
    assert np.array_equal(again[ids[0]], both[ids[0]])
    with pytest.raises(ValueError, match="holds features"):
        randomised_features(tiny_backbone, ids, joints, RenderConfig(), 2, 0, tmp_path / "a.npz", randomised_key("other", 2, 0))


def training_clips():
    rng = np.random.default_rng(0)
    return [TrainingClip(f"c{k}", rng.standard_normal((40, 67)).astype(np.float32),
                         np.full((2, 10, 4), 0.0, np.float32) + np.array([0.0, 1.0])[:, None, None], k % 3,
                         np.stack([np.full((2, 10, 4), 10.0 * (c + 1), np.float32) for c in range(2)])) for k in range(5)]


def test_crops_read_the_clean_features_and_each_filming_and_view_dropout_copies_the_front_view():
    clips = training_clips()
    _, video, _ = crop_batch(clips, 600, 16, np.random.default_rng(0), True, randomised=True)
    versions = video[:, 0, 0, 0].numpy()
    assert set(versions.tolist()) == {0.0, 10.0, 20.0}
    assert all(abs(np.mean(versions == v) - 1 / 3) < 0.06 for v in (0.0, 10.0, 20.0))
    _, video, _ = crop_batch(clips, 400, 16, np.random.default_rng(0), True, view_dropout=0.25)
    front_twice = (video[:, 1] == video[:, 0]).all(dim=(1, 2)).numpy()
    assert abs(front_twice.mean() - 0.25) < 0.06 and set(video[~torch.from_numpy(front_twice), 1, 0, 0].tolist()) == {1.0}


def test_without_randomisation_crops_are_the_paper_recipes_and_the_runs_keep_their_names():
    clips = training_clips()
    bare = [replace(c, randomised=None) for c in clips]
    for a, b in zip(crop_batch(clips, 8, 16, np.random.default_rng(5), True), crop_batch(bare, 8, 16, np.random.default_rng(5), True)):
        assert torch.equal(a, b)
    paper = replace(STAGE1_PRESETS["small"], randomised_copies=0, view_dropout=0.0)
    assert run_name(paper) == "dualae-0bdb96c8"                     # the name the paper's recipe was trained under
    assert run_name(replace(paper, randomised_copies=2)) != run_name(paper) != run_name(replace(paper, view_dropout=0.25))
    assert {f.name for f in fields(paper)} >= {"randomised_copies", "view_dropout"}


def test_stage1_reads_its_own_references_at_distance_zero_and_names_their_styles():
    torch.manual_seed(0)
    model = DualAE(STAGE1_CONFIG).eval()
    rng = np.random.default_rng(0)
    styles = [f"s{k}" for k in range(STAGE1_CONFIG.num_styles)]
    references = {f"c{k}": StyleReference("", f"c{k}", rng.standard_normal((2, 6, 24)).astype(np.float32)) for k in range(6)}
    with torch.no_grad():
        named = {c: styles[model.style_head(model.encode_video(torch.from_numpy(r.video_features)[None]).mean(-1))[0].argmax()]
                 for c, r in references.items()}
    labelled = {c: replace(r, name=named[c] if int(c[1:]) % 2 else styles[(styles.index(named[c]) + 1) % len(styles)])
                for c, r in references.items()}
    reading = stage1_reading(model, labelled, labelled, styles)
    assert reading == {"head_accuracy": 0.5, "token_cosine_distance_median": pytest.approx(0.0, abs=1e-6)}
    other = {c: replace(r, video_features=-r.video_features) for c, r in labelled.items()}
    assert stage1_reading(model, other, labelled, styles)["token_cosine_distance_median"] > 0.01


def test_randomised_video_statistics_cover_the_filmings():
    from minivista.dualae_training import video_statistics
    clips = training_clips()
    clean_mean, clean_std = video_statistics(clips)
    mean, std = video_statistics(clips, randomised=True)
    assert np.allclose(clean_mean, [[0.0] * 4, [1.0] * 4]) and np.all(clean_std < 1e-5)
    everything = np.concatenate([np.concatenate([c.video] + list(c.randomised), axis=1) for c in clips], axis=1)
    assert np.allclose(mean, everything.mean(1)) and np.allclose(std, everything.std(1) + 1e-6) and np.all(std > 5)


def test_a_randomised_config_refuses_data_without_its_filmings(tmp_path):
    from minivista.dualae_training import Stage1Data, train_dualae
    small = STAGE1_PRESETS["small"]
    data = Stage1Data(None, ["a", "b", "c"], {"train": []}, {"train": [replace(c, randomised=None) for c in training_clips()]})
    with pytest.raises(ValueError, match="lacks them"):
        train_dualae(replace(small, randomised_copies=2), data, tmp_path, "key")


def test_the_probes_conditions_keep_one_family_of_the_same_wild_draw_each():
    from minivista.domain_randomisation import FAMILIES, family_shift, probe_conditions
    conditions = probe_conditions(3)
    assert list(conditions) == ["clean", "file-path"] + [f"wild, {f} only" for f in FAMILIES] + ["wild"]
    assert conditions["clean"](0) == Shift("none")
    wild = conditions["wild"](5)
    assert wild == random_shift(np.random.default_rng([3, 5]))
    for family, names in FAMILIES.items():
        alone = conditions[f"wild, {family} only"](5)
        assert alone == family_shift(wild, family)
        assert all(getattr(alone, f.name) == getattr(wild if f.name in names else Shift("none"), f.name)
                   for f in fields(Shift) if f.name != "name")
