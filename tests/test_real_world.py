"""The path to the real datasets and weights: linking a world, the paper scale, pretrained ViViT and CLIP."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from minivista.config import SCALES, get_scale
from minivista import pipeline
from minivista.pipeline import world_dir
from minivista.data import MotionDataset, read_meta
from minivista.dualae import DOWNSAMPLE
from minivista.real_world import link_world
from minivista.dualae_training import STAGE1_PRESETS
from minivista.vista_training import STAGE2_PRESETS
from minivista.text import CLIP_WEIGHTS_ENV, MissingTextEncoder, make_text_encoder
from minivista.video_features import PRETRAINED_ENV, frozen_backbone as kept_backbone
from minivista.vivit import PRESETS


def write_dataset(root, ids, feature_dim, statistics=True):
    """A few clips in HumanML3D's layout: 263-dim features like the real release."""
    rng = np.random.default_rng(0)
    for folder in ("new_joint_vecs", "new_joints", "texts"):
        (root / folder).mkdir(parents=True)
    for clip_id in ids:
        np.save(root / "new_joint_vecs" / f"{clip_id}.npy", rng.standard_normal((60, feature_dim)).astype(np.float32))
        np.save(root / "new_joints" / f"{clip_id}.npy", rng.standard_normal((60, 22, 3)).astype(np.float32))
        (root / "texts" / f"{clip_id}.txt").write_text("a person walks forward.#a/DET person/NOUN#0.0#0.0\n")
    (root / "train.txt").write_text("\n".join(ids[:-1]) + "\n")
    (root / "test.txt").write_text(ids[-1] + "\n")
    if statistics:
        np.save(root / "Mean.npy", np.zeros(feature_dim, np.float32))
        np.save(root / "Std.npy", np.ones(feature_dim, np.float32))


@pytest.fixture
def real_datasets(tmp_path):
    write_dataset(tmp_path / "HumanML3D", ["000001", "000002", "000003"], 263)
    write_dataset(tmp_path / "100STYLE", ["Aeroplane_FW_00", "Robot_BW_01", "Chicken_FR_02", "Robot_ID_03"], 263,
                  statistics=False)
    return tmp_path / "HumanML3D", tmp_path / "100STYLE"


def test_link_world_makes_a_world_the_loaders_read(real_datasets, tmp_path):
    humanml3d, style100 = real_datasets
    summary = link_world(humanml3d, style100, tmp_path / "world")
    assert summary["styles"] == ["Aeroplane", "Chicken", "Robot"]
    world = tmp_path / "world"
    assert (world / "content" / "new_joint_vecs").is_symlink()           # linked in place, not copied
    meta = read_meta(world / "style")
    assert meta[0] == {"id": "Aeroplane_FW_00", "style": "Aeroplane", "content_code": "FW", "split": "train"}
    style = MotionDataset(world / "style", "train", known_styles=tuple(summary["styles"]))
    assert [clip.style for clip in style] == ["Aeroplane", "Robot", "Chicken"]
    assert style[0].features.shape == (60, 67)                               # 263 dims read as their first 67
    content = MotionDataset(world / "content", "test")
    assert len(content) == 1 and content[0].captions[0].text == "a person walks forward."
    # Linking again is harmless; keeping only some styles rewrites the split lists to match.
    kept = link_world(humanml3d, style100, world, styles=["Robot"])
    assert kept["styles"] == ["Robot"]
    assert (world / "style" / "train.txt").read_text().split() == ["Robot_BW_01"]
    assert (world / "style" / "test.txt").read_text().split() == ["Robot_ID_03"]


def test_link_world_refuses_what_is_not_a_dataset_or_a_used_folder(real_datasets, tmp_path):
    humanml3d, style100 = real_datasets
    with pytest.raises(FileNotFoundError, match="HumanML3D's layout"):
        link_world(tmp_path / "nowhere", style100, tmp_path / "world")
    (tmp_path / "used" / "content" / "new_joints").mkdir(parents=True)
    with pytest.raises(FileExistsError, match="empty world folder"):
        link_world(humanml3d, style100, tmp_path / "used")
    with pytest.raises(ValueError, match="no 100STYLE clip"):
        link_world(humanml3d, style100, tmp_path / "world", styles=["Superman"])


def test_the_real_data_scale_says_how_to_link_its_world(real_datasets, tmp_path, monkeypatch):
    monkeypatch.setenv("MINIVISTA_ARTIFACTS", str(tmp_path / "artifacts"))
    scale = get_scale("paper")
    with pytest.raises(FileNotFoundError, match="link-world"):
        pipeline.world(scale)
    link_world(*real_datasets, world_dir(scale))
    assert pipeline.world(scale) == world_dir(scale)
    from data_synth import build_datasets
    with pytest.raises(ValueError, match="real datasets"):
        build_datasets(tmp_path / "synthetic", scale)


def test_paper_scale_sizes_fit_together():
    scale = SCALES["paper"]
    backbone = PRESETS[scale.video.backbone]
    assert scale.render.resolution == backbone.image_size == 224
    # One tubelet step must cover one latent step: t video frames x frame stride = 4 motion frames.
    assert backbone.tubelet[0] * scale.render.frame_stride == DOWNSAMPLE
    dualae, vista = STAGE1_PRESETS["paper"].dualae, STAGE2_PRESETS["paper"].vista
    assert dualae.video_dim == backbone.width == 768
    assert vista.token_dim == dualae.latent_dim and vista.pooled_dim == 2 * dualae.latent_dim
    assert STAGE2_PRESETS["paper"].text_encoder == "clip" and vista.text_dim == 512


def test_clip_weights_come_from_the_argument_or_the_environment(tmp_path, monkeypatch):
    monkeypatch.delenv(CLIP_WEIGHTS_ENV, raising=False)
    with pytest.raises(MissingTextEncoder, match=CLIP_WEIGHTS_ENV):
        make_text_encoder("clip")
    monkeypatch.setenv(CLIP_WEIGHTS_ENV, str(tmp_path / "ViT-B-32.pt"))
    with pytest.raises(MissingTextEncoder, match="not found at .*ViT-B-32.pt"):
        make_text_encoder("clip")


def hf_tiny_vivit(transformers):
    tiny = PRESETS["tiny"]
    config = transformers.VivitConfig(image_size=tiny.image_size, num_frames=tiny.num_frames, tubelet_size=list(tiny.tubelet),
                                      hidden_size=tiny.width, num_hidden_layers=tiny.depth, num_attention_heads=tiny.heads,
                                      intermediate_size=tiny.mlp_dim, hidden_act="gelu_pytorch_tanh", layer_norm_eps=1e-6)
    torch.manual_seed(0)
    return transformers.VivitModel(config, add_pooling_layer=False).eval()


def frozen_backbone(scale, folder):
    """The backbone kept in `folder`: weights from $MINIVISTA_VIVIT_WEIGHTS need no world or renders."""
    return kept_backbone(folder / "vivit", folder / "world" / "style", folder / "videos", folder / "features", scale.video,
                         scale.render, scale.seed)


def test_pretrained_weights_become_the_frozen_backbone_once(tmp_path, monkeypatch):
    transformers = pytest.importorskip("transformers", reason="transformers is a test extra: pip install -e '.[test]'")
    reference = hf_tiny_vivit(transformers)
    weights = tmp_path / "pytorch_model.bin"
    torch.save(reference.state_dict(), weights)
    monkeypatch.setenv("MINIVISTA_ARTIFACTS", str(tmp_path / "artifacts"))
    monkeypatch.setenv(PRETRAINED_ENV, str(weights))
    scale = get_scale("ci")
    backbone, report = frozen_backbone(scale, tmp_path)
    assert report["choice"] == "pretrained" and report["source"] == str(weights)
    pixels = torch.rand(1, 16, 3, 64, 64) * 2 - 1
    with torch.no_grad():
        expected = reference(pixel_values=pixels).last_hidden_state
        assert (backbone(pixels) - expected).abs().max() < 1e-5
        monkeypatch.delenv(PRETRAINED_ENV)  # made once: later calls read backbone.json and the saved copy
        again, again_report = frozen_backbone(scale, tmp_path)
        assert again_report == json.loads(json.dumps(report)) and torch.equal(again(pixels), backbone(pixels))
    assert not any(p.requires_grad for p in again.parameters())


def test_the_paper_backbone_needs_its_weights(tmp_path, monkeypatch):
    monkeypatch.setenv("MINIVISTA_ARTIFACTS", str(tmp_path / "artifacts"))
    monkeypatch.delenv(PRETRAINED_ENV, raising=False)
    scale = get_scale("ci")
    with pytest.raises(FileNotFoundError, match=PRETRAINED_ENV):
        frozen_backbone(replace(scale, video=replace(scale.video, backbone="b16x2")), tmp_path)
    monkeypatch.setenv(PRETRAINED_ENV, str(tmp_path / "missing.bin"))
    with pytest.raises(FileNotFoundError, match="no such file"):
        frozen_backbone(scale, tmp_path)


def test_link_world_command(real_datasets, tmp_path, monkeypatch):
    from minivista.__main__ import main
    monkeypatch.setenv("MINIVISTA_ARTIFACTS", str(tmp_path / "artifacts"))
    humanml3d, style100 = real_datasets
    main(["link-world", "--humanml3d", str(humanml3d), "--style100", str(style100), "--styles", "Robot, Chicken"])
    summary = json.loads((world_dir(get_scale("paper")) / "world.json").read_text())
    assert summary["styles"] == ["Robot", "Chicken"] and summary["counts"]["style"] == 3
    with pytest.raises(ValueError, match="synthetic"):
        main(["link-world", "--humanml3d", str(humanml3d), "--style100", str(style100), "--scale", "small"])
    with pytest.raises(ValueError, match="transfer set"):
        main(["evaluate", "--scale", "paper"])


# ---------------------------------------------------------------------------------------------
# The dry run: a stand-in in the real layout, through the paper scale's data path
# ---------------------------------------------------------------------------------------------

def test_the_stand_in_writes_humanml3d_263_dims_from_the_world(ci_world, tmp_path):
    from data_synth.real_layout import features_263, write_real_layout
    from minivista.skeleton import OFFSET_DIRECTIONS, PARENTS
    humanml3d, style100 = write_real_layout(ci_world, tmp_path)
    first = read_meta(ci_world / "content")[0]["id"]
    features = np.load(humanml3d / "new_joint_vecs" / "000000.npy")
    joints = np.load(ci_world / "content" / "new_joints" / f"{first}.npy")
    assert features.shape == (len(joints), 263) and np.load(humanml3d / "Std.npy").shape == (263,)
    assert np.array_equal(features[:, :67], np.load(ci_world / "content" / "new_joint_vecs" / f"{first}.npy"))
    assert not (style100 / "Mean.npy").exists() and (style100 / "new_joint_vecs" / "Aeroplane_FW_000.npy").exists()
    # rot: each 6D holds two orthonormal columns whose rotation turns the rest direction onto the bone
    six = features[:, 67:193].reshape(-1, 21, 6)
    first_column, second_column = six[..., :3], six[..., 3:]
    assert np.allclose(np.linalg.norm(first_column, axis=-1), 1, atol=1e-5)
    assert np.allclose(np.sum(first_column * second_column, axis=-1), 0, atol=1e-5)
    third = np.cross(first_column, second_column)
    rotation = np.stack([first_column, second_column, third], axis=-1)                 # (T, 21, 3, 3)
    rest = OFFSET_DIRECTIONS[1:] / np.linalg.norm(OFFSET_DIRECTIONS[1:], axis=-1, keepdims=True)
    turned = np.einsum("tjab,jb->tja", rotation, rest)
    world_bones = joints[:, 1:] - joints[:, list(PARENTS[1:])]
    assert np.allclose(turned[..., 1], world_bones[..., 1] / np.linalg.norm(world_bones, axis=-1), atol=1e-4)  # yaw leaves Y
    # local velocity: the pelvis's horizontal speed and climb; foot contacts: a still foot is in contact
    pelvis = features[:-1, 193:196]
    step = joints[1:, 0] - joints[:-1, 0]
    assert np.allclose(np.linalg.norm(pelvis[:, [0, 2]], axis=-1), np.linalg.norm(step[:, [0, 2]], axis=-1), atol=1e-5)
    assert np.allclose(pelvis[:, 1], step[:, 1], atol=1e-6)
    still = np.repeat(joints[:1], 5, axis=0)
    assert (features_263(np.zeros((5, 67), np.float32), still)[:, 259:263] == 1).all()


@pytest.mark.slow
def test_a_dry_run_of_the_paper_data_path_links_trains_and_samples(ci_world, tmp_path, monkeypatch):
    """`link-world` over the stand-in, then `train` (Stage 1 first) and `sample` on the `dryrun` scale:
    the real path (symbolic links, 263-dim files read as 67, HumanML3D's statistics, renders of
    new_joints/) at the ci's widths, 8 steps a stage."""
    from data_synth.real_layout import write_real_layout
    from minivista.__main__ import main
    from minivista.training import load_checkpoint
    monkeypatch.setenv("MINIVISTA_ARTIFACTS", str(tmp_path / "artifacts"))
    humanml3d, style100 = write_real_layout(ci_world, tmp_path / "datasets")
    main(["link-world", "--scale", "dryrun", "--humanml3d", str(humanml3d), "--style100", str(style100)])
    scale = get_scale("dryrun")
    world = world_dir(scale)
    assert (world / "style" / "new_joint_vecs").resolve() == (style100 / "new_joint_vecs").resolve()
    assert np.load(world / "content" / "new_joint_vecs" / "000000.npy").shape[1] == 263
    main(["train", "--scale", "dryrun"])
    stage1 = load_checkpoint(pipeline.dualae_run_dir(scale) / "checkpoint.pt")
    stage2 = load_checkpoint(pipeline.vista_run_dir(scale) / "checkpoint.pt")
    assert stage1["step"] == stage2["step"] == 8 and not (stage1["skipped"] or stage2["skipped"])
    assert all(np.isfinite(h["total"]) for h in stage1["history"] + stage2["history"])
    main(["sample", "--scale", "dryrun", "--text", "a person walks forward", "--style", "Aeroplane", "--out",
          str(tmp_path / "walk.gif"), "--joints", str(tmp_path / "walk.npy")])
    walk = np.load(tmp_path / "walk.npy")
    assert walk.shape == (120, 22, 3) and np.isfinite(walk).all()
