"""data.py: the loader reads the synthetic and the real HumanML3D layouts, clear errors, seeded subsets."""

import numpy as np
import pytest

from minivista.data import MotionDataset, parse_text_file


def test_loader_reads_synthetic_layout(ci_world):
    data = MotionDataset(ci_world / "style", "train")
    assert len(data) > 0 and data[0].features.shape[1] == 67 and len(data[0].captions) >= 3
    assert len(data.styles()) > 5


def test_loader_reads_real_humanml3d_layout(tmp_path, humanml3d_fixture):
    (tmp_path / "new_joint_vecs").mkdir()
    (tmp_path / "texts").mkdir()
    np.save(tmp_path / "new_joint_vecs" / "012314.npy", humanml3d_fixture["new_joint_vecs_012314"])
    np.save(tmp_path / "new_joint_vecs" / "Robot_FW_01.npy", humanml3d_fixture["new_joint_vecs_012314"])
    (tmp_path / "texts" / "012314.txt").write_text("a man walks.#a/DET man/NOUN walk/VERB#0.0#2.5\n")
    (tmp_path / "train.txt").write_text("012314\nRobot_FW_01\n")
    np.save(tmp_path / "Mean.npy", humanml3d_fixture["Mean"])
    np.save(tmp_path / "Std.npy", humanml3d_fixture["Std"])
    data = MotionDataset(tmp_path, "train", known_styles=("Robot",))
    assert [c.style for c in data] == ["neutral", "Robot"] and data[0].features.shape == (170, 67)
    assert data.caption_frames(data[0].captions[0]) == slice(0, 50)
    assert data.normalizer.mean.shape == (67,)


def test_loader_errors_are_clear(tmp_path):
    with pytest.raises(FileNotFoundError, match="python -m data_synth"):
        MotionDataset(tmp_path, "train")
    with pytest.raises(ValueError, match="caption#tokens#start#end"):
        parse_text_file("just a caption")


def test_seeded_subset_is_reproducible_ordered_and_capped():
    from minivista.data import seeded_subset
    items = list(range(100))
    first = seeded_subset(items, 10, seed=3)
    assert first == seeded_subset(items, 10, seed=3) and first == sorted(first) and len(set(first)) == 10
    assert first != seeded_subset(items, 10, seed=4)
    assert seeded_subset(items[:5], 10, seed=3) == items[:5]
