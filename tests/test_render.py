"""render.py: both views show the body inside the frame, domain knobs change the image, bad input, resumable datasets."""

import numpy as np
import pytest

from minivista.config import RenderConfig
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
