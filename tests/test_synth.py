"""data_synth: every style on every action is plausible, styles keep the path, the datasets agree with their meta, captions vary."""

import json

import numpy as np
import pytest

from data_synth import ACTIONS, STYLE_NAMES, build_datasets, perform, sample_content
from data_synth.captions import captions, tokenize
from minivista.metrics import foot_skating_ratio
from minivista.skeleton import BONE_LENGTHS, bone_lengths


@pytest.mark.parametrize("action", sorted(ACTIONS))
def test_every_style_on_every_action_is_plausible(action):
    for style in STYLE_NAMES:
        rng = np.random.default_rng([11, STYLE_NAMES.index(style)])
        params = ACTIONS[action].sample(rng)
        joints = perform([(action, params)], "single", style, rng)
        assert np.isfinite(joints).all()
        assert len(joints) == params["frames"] + 1
        assert joints[..., 1].min() > -1e-9, "a joint goes below the floor"
        np.testing.assert_allclose(bone_lengths(joints), np.broadcast_to(BONE_LENGTHS[1:], (len(joints), 21)), atol=1e-9)
        speed = np.linalg.norm(np.diff(joints, axis=0), axis=-1).max() * 20
        assert speed < 12.0, f"{style} {action}: a joint moves at {speed:.1f} m/s"
        assert foot_skating_ratio(joints) <= 0.02, f"{style} {action} skates"


def test_styles_do_not_change_the_path():
    rng = np.random.default_rng(2)
    params = ACTIONS["walk_circle"].sample(rng)
    reference = perform([("walk_circle", params)], "single", "neutral", np.random.default_rng(0))
    for style in STYLE_NAMES:
        joints = perform([("walk_circle", params)], "single", style, np.random.default_rng(0))
        path = np.linalg.norm(np.diff(joints[:, 0, [0, 2]], axis=0), axis=-1).sum()
        path_ref = np.linalg.norm(np.diff(reference[:, 0, [0, 2]], axis=0), axis=-1).sum()
        net = np.linalg.norm(joints[-1, 0, [0, 2]] - joints[0, 0, [0, 2]])
        net_ref = np.linalg.norm(reference[-1, 0, [0, 2]] - reference[0, 0, [0, 2]])
        assert abs(path - path_ref) < 0.1 * path_ref and abs(net - net_ref) < 0.15, style


def test_styles_change_the_pose():
    rng = np.random.default_rng(3)
    params = ACTIONS["walk"].sample(rng)
    poses = {s: perform([("walk", params)], "single", s, np.random.default_rng(0)) for s in STYLE_NAMES}
    for style in STYLE_NAMES[1:]:
        assert np.abs(poses[style][:, 13:] - poses["neutral"][:, 13:]).mean() > 0.02, style


def test_compositions_and_the_conflict_case():
    rng = np.random.default_rng(4)
    walk, clap = ACTIONS["walk"].sample(rng), ACTIONS["clap"].sample(rng)
    clap["frames"] = walk["frames"]
    joints = perform([("walk", walk), ("clap", clap)], "concurrent", "Aeroplane", rng)
    assert joints[-1, 0, 2] - joints[0, 0, 2] > 1.0  # still walks forward
    text = captions([("walk", walk), ("clap", clap)], "concurrent", rng, count=12)
    assert len(text) == 12 and all("clap" in c or "applaud" in c for c in text)
    assert any(" while walking forward" in c for c in text), "the paper's word order is missing"
    for seed in range(20):
        parts, mode = sample_content(np.random.default_rng(seed))
        assert 40 <= sum(p["frames"] for _, p in parts[: 1 if mode == "concurrent" else 2]) <= 196


def test_unknown_style_or_action_is_a_clear_error():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="unknown style"):
        perform([("walk", ACTIONS["walk"].sample(rng))], "single", "Pirate", rng)
    with pytest.raises(ValueError, match="unknown action"):
        perform([("moonwalk", {"frames": 50})], "single", "neutral", rng)


def test_tokens_in_humanml3d_format():
    assert tokenize("A person walks forward.") == "a/DET person/NOUN walk/VERB forward/ADV"


def test_build_is_deterministic_and_consistent(ci_world, tmp_path):
    again = tmp_path / "again"
    build_datasets(again, "ci", seed=0)
    first = np.load(ci_world / "content" / "new_joint_vecs" / "C000007.npy")
    np.testing.assert_array_equal(first, np.load(again / "content" / "new_joint_vecs" / "C000007.npy"))
    other = tmp_path / "other"
    build_datasets(other, "ci", seed=1)
    assert not np.array_equal(first, np.load(other / "content" / "new_joint_vecs" / "C000007.npy"))


@pytest.mark.parametrize("name", ["content", "style", "transfer"])
def test_files_agree_with_meta(ci_world, name):
    root = ci_world / name
    records = [json.loads(line) for line in (root / "meta.jsonl").read_text().splitlines()]
    split_ids = {s: (root / f"{s}.txt").read_text().split() for s in ("train", "val", "test")}
    assert sorted(sum(split_ids.values(), [])) == sorted(r["id"] for r in records)
    for record in records:
        features = np.load(root / "new_joint_vecs" / f"{record['id']}.npy")
        joints = np.load(root / "new_joints" / f"{record['id']}.npy")
        assert features.shape == (record["frames"], 67) and joints.shape == (record["frames"], 22, 3)
        assert 40 <= record["frames"] <= 196 and record["id"] in split_ids[record["split"]]
        lines = (root / "texts" / f"{record['id']}.txt").read_text().splitlines()
        assert len(lines) >= 3 and len({line.split("#")[0] for line in lines}) == len(lines)
        assert all(line.count("#") == 3 for line in lines)
    assert (root / "Mean.npy").exists() and np.load(root / "Std.npy").shape == (67,)


def test_transfer_pairs_share_content(ci_world):
    records = {json.loads(l)["id"]: json.loads(l) for l in (ci_world / "transfer" / "meta.jsonl").read_text().splitlines()}
    styled = [r for r in records.values() if r["style"] != "neutral"]
    assert styled and all(r["source_id"] in records for r in styled)
    for record in styled:
        source = records[record["source_id"]]
        assert record["parts"] == source["parts"] and record["captions"] == source["captions"]
        assert record["split"] == source["split"]


def test_style_set_has_every_style_and_code(ci_world):
    records = [json.loads(l) for l in (ci_world / "style" / "meta.jsonl").read_text().splitlines()]
    assert {r["style"] for r in records} == set(STYLE_NAMES)
    assert {r["content_code"] for r in records} == {"FW", "BW", "FR", "BR", "SW", "SR", "ID"}


def test_caption_variety(ci_world):
    files = sorted((ci_world / "content" / "texts").glob("*.txt"))
    per_motion = [[l.split("#")[0].lower() for l in p.read_text().splitlines()] for p in files]
    assert min(len(set(captions)) for captions in per_motion) >= 3
    texts = [c for captions in per_motion for c in captions]
    assert len(set(texts)) > 0.5 * len(texts)
    assert len({w for t in texts for w in t.replace(",", " ").replace(".", " ").split()}) > 100


@pytest.mark.parametrize("seed", range(6))
def test_sampled_compositions_are_plausible(seed):
    """Sequences and concurrent pairs in random styles: human speeds, no skating, planted feet on the floor."""
    for k in range(10):
        rng = np.random.default_rng([seed, k])
        parts, mode = sample_content(rng)
        style = STYLE_NAMES[int(rng.integers(len(STYLE_NAMES)))]
        joints = perform(parts, mode, style, rng)
        label = f"{mode} {'+'.join(p for p, _ in parts)} in {style}"
        assert np.linalg.norm(np.diff(joints, axis=0), axis=-1).max() * 20 < 12.0, label
        assert foot_skating_ratio(joints) <= 0.02, label
        assert joints[:, 0, 1].min() > 0.4, f"{label}: the pelvis drops to {joints[:, 0, 1].min():.2f} m"
        toes = joints[:, [10, 11]]
        still = np.linalg.norm(np.diff(toes[..., [0, 2]], axis=0), axis=-1) < 1e-4        # (T-1, 2)
        low = toes[:-1, :, 1] < 0.05
        assert np.abs(toes[:-1, :, 1][still & low]).max() < 1e-6, f"{label}: a planted toe hovers"
