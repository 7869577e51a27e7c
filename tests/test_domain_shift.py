"""The study's shifted renders: each shift changes what it names and nothing else."""

import numpy as np
import pytest

from minivista.config import RenderConfig
from minivista.domain_shift import ALL_AT_ONCE, SHIFTS, Shift, clutter_texture, combined, film, scaled_body
from minivista.render import Renderer


@pytest.fixture(scope="module")
def clip(ci_world):
    return np.load(sorted((ci_world / "style" / "new_joints").glob("*.npy"))[0])[:40]


@pytest.fixture(scope="module")
def unshifted(clip):
    with Renderer(RenderConfig()) as renderer:
        return renderer.render_views(clip)


def test_no_shift_films_exactly_the_training_renders(clip, unshifted):
    assert np.array_equal(film(clip, Shift("none"), RenderConfig()), unshifted)


def test_a_quarter_turn_of_the_front_camera_is_the_left_view(clip, unshifted):
    turned = film(clip, Shift("turned", azimuth=90.0), RenderConfig())[0]
    assert np.abs(turned.astype(int) - unshifted[1]).mean() < 0.5


def test_a_circling_camera_starts_where_the_fixed_one_is_and_then_moves_away(clip, unshifted):
    circling = film(clip, Shift("circling", orbit=45.0), RenderConfig())[0]
    assert np.array_equal(circling[0], unshifted[0, 0])
    differences = np.abs(circling.astype(int) - unshifted[0]).mean(axis=(1, 2, 3))
    assert differences[-1] > differences[1] > 0


def test_a_scaled_body_does_the_same_motion_over_the_same_floor_path(clip):
    taller = scaled_body(clip, 1.2)
    assert np.allclose(taller[:, 0, [0, 2]], clip[:, 0, [0, 2]])
    assert np.allclose(taller[..., 1], 1.2 * clip[..., 1])
    assert np.allclose(np.linalg.norm(taller[:, 15] - taller[:, 0], axis=-1), 1.2 * np.linalg.norm(clip[:, 15] - clip[:, 0], axis=-1))


def test_scene_shifts_change_the_scene_and_leave_the_body(clip, unshifted):
    config = RenderConfig()
    body = np.abs(unshifted.astype(int) - np.round(255 * np.asarray(config.background))).max(axis=-1) > 12
    cluttered = film(clip, Shift("clutter", clutter=True), config)
    assert np.array_equal(cluttered[body], unshifted[body])
    texture = clutter_texture(config.resolution)
    assert np.array_equal(cluttered[~body], np.broadcast_to(texture, cluttered.shape)[~body])
    hidden = film(clip, Shift("legs hidden", occlusion=0.25), config)
    assert np.all(hidden[:, :, 48:] == (90, 80, 70)) and np.array_equal(hidden[:, :, :48], unshifted[:, :, :48])
    dim = film(clip, Shift("dim", light=0.5), config)
    assert np.abs(dim.astype(int) - np.round(unshifted * 0.5)).max() <= 1
    one = film(clip, Shift("one view", single_view=True), config)
    assert np.array_equal(one[0], unshifted[0]) and np.array_equal(one[1], unshifted[0])


def test_body_and_camera_shifts_reach_the_renderer():
    shift = Shift("several", camera_distance=7.0, limb_radius=0.07, body_color=(0, 0, 1), background=(0, 0, 0))
    config = shift.render_config(RenderConfig())
    assert (config.camera_distance, config.limb_radius, config.body_color, config.background) == (7.0, 0.07, (0, 0, 1), (0, 0, 0))
    assert config.resolution == RenderConfig().resolution and config.camera_height == RenderConfig().camera_height


def test_all_at_once_carries_every_shift_but_the_closer_camera():
    assert len({s.name for s in SHIFTS}) == len(SHIFTS)
    for shift in (s for s in SHIFTS if s.name != "closer camera"):
        for name, value in shift.__dict__.items():
            if name != "name" and value != getattr(Shift("none"), name):
                assert getattr(ALL_AT_ONCE, name) == value, (shift.name, name)
    assert combined("two", Shift("a", azimuth=10.0), Shift("b", light=0.5)) == Shift("two", azimuth=10.0, light=0.5)


def test_the_file_paths_steps_alone_identity_is_the_render_and_a_shift_moves_it(clip, unshifted, tmp_path):
    from minivista.domain_shift import file_path_steps
    front = unshifted[0]
    steps = file_path_steps(front, RenderConfig(), tmp_path, "clip")
    assert all(frames.shape == front.shape and frames.dtype == np.uint8 for frames in steps.values())
    assert np.array_equal(steps["front view twice"], front)
    assert np.abs(steps["exact box (identity)"].astype(int) - front).max() <= 1
    moved = steps["exact box, 1 px to the side"].astype(int)          # the box one pixel right: the figure one pixel left
    assert np.abs(moved[..., :-1, :] - front[..., 1:, :]).mean() < 0.2 * np.abs(moved - front).mean()
    assert (tmp_path / "clip.mp4").exists()                            # the H.264 round trip's file
