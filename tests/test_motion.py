"""motion.py and skeleton.py: forward kinematics, the 67 features against real HumanML3D, their inverse, normalisation."""

import numpy as np
import pytest
import torch

from data_synth import ACTIONS, perform
from minivista.motion import Normalizer, canonicalize, features_to_joints, joints_to_features
from minivista.skeleton import BONE_LENGTHS, NUM_JOINTS, PARENTS, bone_lengths, forward_kinematics


def test_parents_follow_the_kinematic_chain():
    assert PARENTS[0] == -1 and PARENTS[15] == 12 and PARENTS[21] == 19 and PARENTS[10] == 7
    assert all(PARENTS[j] < j for j in range(1, NUM_JOINTS))


def test_forward_kinematics_keeps_bone_lengths_for_random_rotations():
    rng = np.random.default_rng(1)
    rotations = rng.normal(scale=1.0, size=(4, 30, NUM_JOINTS, 3))
    joints = forward_kinematics(rotations, rng.normal(size=(4, 30, 3)))
    assert joints.shape == (4, 30, NUM_JOINTS, 3) and isinstance(joints, np.ndarray)
    np.testing.assert_allclose(bone_lengths(joints), np.broadcast_to(BONE_LENGTHS[1:], (4, 30, 21)), atol=1e-12)


def test_forward_kinematics_torch_in_torch_out_and_identity_is_rest_pose():
    joints = forward_kinematics(torch.zeros(NUM_JOINTS, 3, dtype=torch.float64), torch.zeros(3, dtype=torch.float64))
    assert isinstance(joints, torch.Tensor)
    np.testing.assert_allclose(joints[4].numpy(), [0.1031, -0.3936, 0.0], atol=1e-12)  # left knee below left hip


def test_forward_kinematics_rejects_bad_shapes():
    with pytest.raises(ValueError, match="local_rotations"):
        forward_kinematics(np.zeros((5, 21, 3)), np.zeros((5, 3)))


def test_recover_matches_humanml3d_fixture(humanml3d_fixture):
    joints = features_to_joints(humanml3d_fixture["new_joint_vecs_012314"][:, :67])
    assert np.abs(joints - humanml3d_fixture["new_joints_012314"]).max() < 1e-4


def test_features_match_humanml3d_fixture_on_frames_1_to_120(humanml3d_fixture):
    features = joints_to_features(humanml3d_fixture["new_joints_012314"])
    error = np.abs(features[1:121] - humanml3d_fixture["new_joint_vecs_012314"][1:121, :67])
    assert error.max() < 1e-4


def test_humanml3d_statistics_restrict_to_67_dims(humanml3d_fixture):
    normalizer = Normalizer.from_humanml3d(humanml3d_fixture["Mean"], humanml3d_fixture["Std"])
    assert normalizer.mean.shape == (67,)


@pytest.mark.parametrize("action", sorted(ACTIONS))
def test_round_trip_on_canonical_synthetic_motion(action):
    rng = np.random.default_rng(3)
    joints = perform([(action, ACTIONS[action].sample(rng))], "single", "neutral", rng)
    recovered = features_to_joints(joints_to_features(joints))
    assert np.abs(recovered - joints[:-1]).max() < 1e-5


def test_round_trip_torch_batched():
    rng = np.random.default_rng(4)
    joints = perform([("walk_circle", dict(direction="left", radius=1.0, speed=1.2, step_height=0.08, frames=120))], "single", "neutral", rng)
    batch = torch.from_numpy(np.stack([joints, joints]))
    features = joints_to_features(batch)
    assert isinstance(features, torch.Tensor) and features.shape == (2, len(joints) - 1, 67)
    assert (features_to_joints(features) - batch[:, :-1]).abs().max() < 1e-5


def test_turning_through_180_degrees_is_recovered():
    rng = np.random.default_rng(5)
    joints = perform([("turn_in_place", dict(direction="right", angle=180.0, frames=70))], "single", "neutral", rng)
    joints = np.concatenate([joints, perform([("turn_in_place", dict(direction="right", angle=180.0, frames=70))], "single", "neutral", rng)[1:]])
    joints = canonicalize(joints)
    assert np.abs(features_to_joints(joints_to_features(joints)) - joints[:-1]).max() < 1e-5


def test_features_are_invariant_to_placement():
    rng = np.random.default_rng(6)
    joints = perform([("walk", ACTIONS["walk"].sample(rng))], "single", "neutral", rng)
    angle = 1.1
    rotation = np.array([[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]])
    moved = joints @ rotation.T + np.array([3.0, 0.0, -2.0])
    np.testing.assert_allclose(joints_to_features(moved), joints_to_features(joints), atol=1e-9)


@pytest.mark.parametrize("bad, message", [
    (np.zeros((10, 21, 3)), "shape"), (np.full((10, 22, 3), np.nan), "NaN"), (np.zeros((1, 22, 3)), "at least 2"),
])
def test_joints_to_features_rejects_bad_input(bad, message):
    with pytest.raises(ValueError, match=message):
        joints_to_features(bad)


def test_normalizer_groups_share_std_and_round_trips(tmp_path):
    rng = np.random.default_rng(7)
    motions = [rng.normal(size=(50, 67)) * np.linspace(0.1, 3, 67) for _ in range(5)]
    normalizer = Normalizer.fit(motions)
    assert len(set(np.round(normalizer.std[4:67], 6))) == 1 and normalizer.std[1] == normalizer.std[2]
    normalizer.save(tmp_path)
    loaded = Normalizer.load(tmp_path)
    np.testing.assert_allclose(loaded.denormalize(loaded.normalize(motions[0])), motions[0], rtol=1e-5, atol=1e-5)
    (tmp_path / "Std.npy").write_bytes(b"not a numpy file")
    with pytest.raises(ValueError, match="corrupt"):
        Normalizer.load(tmp_path)


def test_foot_skating_ratio_on_a_known_clip_and_with_padding():
    from minivista.metrics import foot_skating_ratio
    frames = 41
    joints = np.zeros((frames, NUM_JOINTS, 3))
    joints[:, 10, 1] = 0.01                                   # left toe on the floor throughout
    joints[:, 11, 1] = 0.3                                    # right foot in the air
    joints[:20, 10, 0] = np.arange(20) * 0.05                 # slides at 1 m/s for the first 19 steps
    joints[20:, 10, 0] = joints[19, 10, 0]
    ratio = foot_skating_ratio(joints)
    assert abs(ratio - 19 / 40) < 1e-9  # every sliding frame: their 5-frame means are all >= 0.6 m/s
    jerk = np.zeros((frames, NUM_JOINTS, 3))
    jerk[:, 10, 1] = 0.01
    jerk[30:, 10, 0] = 0.1                                   # one 2 m/s frame: its 5-frame mean is 0.4 m/s
    assert foot_skating_ratio(jerk) == 0.0
    padded = np.concatenate([joints, np.zeros((20, NUM_JOINTS, 3))])[None]
    padded[0, frames:, 10, 0] = np.arange(20) * 0.1           # garbage in the padding would skate
    assert abs(foot_skating_ratio(padded, lengths=np.array([frames]))[0] - ratio) < 1e-9
