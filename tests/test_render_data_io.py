import os

import numpy as np
import pytest

from minivista.config import RenderConfig, get_scale
from minivista.data import MotionDataset, parse_text_file
from minivista.io import atomic_write_bytes
from minivista.render import Renderer, load_video, render_dataset


@pytest.fixture(scope="module")
def renderer():
    with Renderer(RenderConfig(frame_stride=4)) as r:
        yield r


@pytest.fixture(scope="module")
def walk_joints(ci_world):
    return np.load(ci_world / "style" / "new_joints" / "neutral_FW_000.npy")


def body_mask(frame, background):
    return np.abs(frame.astype(int) - np.array(background) * 255).sum(-1) > 30


def test_renders_show_the_body_inside_the_frame_in_both_views(renderer, walk_joints):
    views = renderer.render_views(walk_joints)
    assert views.dtype == np.uint8 and views.shape[0] == 2 and views.shape[2:] == (64, 64, 3)
    assert views.shape[1] == len(walk_joints[::4])
    for view in views:
        for frame in view:
            mask = body_mask(frame, renderer.config.background)
            assert mask.sum() > 40, "blank frame"
            assert not mask[0].any() and not mask[-1].any() and not mask[:, 0].any() and not mask[:, -1].any()
    assert np.abs(views[0].astype(int) - views[1].astype(int)).mean() > 2, "front and left views are the same"


def test_domain_knobs_change_the_image(walk_joints):
    with Renderer(RenderConfig(limb_radius=0.08, background=(0.2, 0.3, 0.2))) as thick:
        frame = thick.render(walk_joints[:1])[0]
    assert np.abs(frame[0, 0].astype(int) - np.array([51, 76, 51])).max() <= 2
    assert body_mask(frame, (0.2, 0.3, 0.2)).sum() > 120


def test_render_rejects_bad_input(renderer):
    with pytest.raises(ValueError, match=r"\(T, 22, 3\)"):
        renderer.render(np.zeros((5, 21, 3)))
    with pytest.raises(ValueError, match="NaN"):
        renderer.render(np.full((5, 22, 3), np.nan))
    with pytest.raises(ValueError, match="unknown view"):
        renderer.render(np.zeros((5, 22, 3)), view="top")


def test_render_dataset_is_resumable_and_checks_its_config(ci_world, tmp_path):
    ids = ["Robot_FW_000", "Chicken_ID_001"]
    config = RenderConfig(frame_stride=8)
    first = render_dataset(ci_world / "style", tmp_path, config, ids=ids)
    assert first["rendered"] == 2
    again = render_dataset(ci_world / "style", tmp_path, config, ids=ids)
    assert again == {**again, "rendered": 0, "skipped": 2}
    assert load_video(tmp_path, "Robot_FW_000").shape[:1] == (2,)
    with pytest.raises(ValueError, match="another config"):
        render_dataset(ci_world / "style", tmp_path, RenderConfig(frame_stride=2), ids=ids)
    (tmp_path / "Chicken_ID_001.npz").write_bytes(b"half a file")
    with pytest.raises(ValueError, match="corrupt"):
        load_video(tmp_path, "Chicken_ID_001")
    with pytest.raises(FileNotFoundError, match="render_dataset"):
        load_video(tmp_path, "Superman_FW_000")


def test_atomic_write_leaves_no_half_file(tmp_path, monkeypatch):
    target = tmp_path / "a.bin"
    atomic_write_bytes(target, b"old")

    def fail(*args):
        raise OSError("disk full")
    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError):
        atomic_write_bytes(target, b"new content")
    assert target.read_bytes() == b"old" and list(tmp_path.iterdir()) == [target]


def test_atomic_write_gives_the_file_the_umasks_permissions_not_a_private_temporary_files(tmp_path):
    before = os.umask(0o022)
    try:
        atomic_write_bytes(tmp_path / "readable.json", b"{}")
        os.umask(0o077)
        atomic_write_bytes(tmp_path / "private.json", b"{}")
    finally:
        os.umask(before)
    assert (tmp_path / "readable.json").stat().st_mode & 0o777 == 0o644  # readable by the group and others, as open() makes it
    assert (tmp_path / "private.json").stat().st_mode & 0o777 == 0o600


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


def test_scales_and_unknown_scale(monkeypatch):
    assert get_scale("ci").synth.content_motions < get_scale("small").synth.content_motions
    monkeypatch.setenv("MINIVISTA_SCALE", "ci")
    assert get_scale().name == "ci"
    with pytest.raises(ValueError, match="unknown scale"):
        get_scale("huge")


def test_seeded_subset_is_reproducible_ordered_and_capped():
    from minivista.data import seeded_subset
    items = list(range(100))
    first = seeded_subset(items, 10, seed=3)
    assert first == seeded_subset(items, 10, seed=3) and first == sorted(first) and len(set(first)) == 10
    assert first != seeded_subset(items, 10, seed=4)
    assert seeded_subset(items[:5], 10, seed=3) == items[:5]


def test_rendering_check_renders_here_and_names_the_packages_where_rendering_is_broken(monkeypatch):
    from minivista.rendering_check import SYSTEM_PACKAGES, check

    works, message = check()
    assert works, message
    assert "body pixels" in message
    monkeypatch.setenv("LIBGL_DRIVERS_PATH", "/nonexistent")  # Mesa finds no software rasteriser
    works, message = check()
    assert not works
    assert "does not work here" in message and "swrast" in message
    assert f"sudo apt-get install {' '.join(SYSTEM_PACKAGES)}" in message


def test_vtk_messages_drop_colour_codes_time_stamps_and_the_osmesa_advice():
    from minivista.rendering_check import vtk_messages

    stderr = ("\x1b[0m\x1b[33m2026-12-15 05:44:15.031 (   1.215s) [    7EFE13E1DB80]vtkOpenGLRenderWindow.c:691   WARN| "
              "Failed to create a vtkOpenGLRenderWindow subclass\x1b[0m\n"
              "2026-12-15 05:44:15.031 (   1.215s) [  7EFE]vtkOSOpenGLRenderWindow:150   WARN| libOSMesa not found.\n"
              "libEGL warning: no driver\nlibEGL warning: no driver\n")
    assert vtk_messages(stderr) == ["Failed to create a vtkOpenGLRenderWindow subclass", "libEGL warning: no driver"]
