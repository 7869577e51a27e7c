"""A video file as the style reference: formats, sizes, rates, lengths, the crop, and the errors."""

from dataclasses import replace

import numpy as np
import pytest

from minivista.config import RenderConfig
from minivista.render import Renderer
from minivista.sampling import read_style_video
from minivista.skeleton import rest_joints
from minivista.video_file import (MAX_SECONDS, STANDING_HEAD_HEIGHT, crop_and_resize, decode, figure_masks, figure_rows_and_centres, reference_frames,
                                  renderer_framing, resample, write_video)


@pytest.fixture(scope="module")
def walk(ci_world):
    """A style-set clip of the CI world: (T, 22, 3) joints at 20 fps, at least 3 s long."""
    clips = sorted((ci_world / "style" / "new_joints").glob("*.npy"))
    return next(j for j in map(np.load, clips) if len(j) >= 60 and np.ptp(j[:, 0, 0]) + np.ptp(j[:, 0, 2]) > 0.3)


def rows(frames):
    top, bottom, _ = figure_rows_and_centres(figure_masks(frames))
    return top, bottom


@pytest.mark.parametrize("resolution", [64, 128])
def test_the_framing_is_where_the_renderer_puts_a_standing_body(resolution):
    config = replace(RenderConfig(), resolution=resolution)
    framing = renderer_framing(config)
    joints = rest_joints()
    joints[:, 1] -= joints[:, 1].min()
    joints *= STANDING_HEAD_HEIGHT / joints[15, 1]                             # the world's stance
    with Renderer(config) as renderer:
        frame = renderer.render(joints[None], stride=1)[0]
    body_rows = np.flatnonzero((np.abs(frame.astype(int) - frame[0, 0]).max(axis=-1) > 40).any(axis=1))
    assert abs(body_rows[0] - framing.top * resolution) <= 1
    assert abs(body_rows[-1] + 1 - framing.bottom * resolution) <= 1


@pytest.mark.parametrize("suffix", [".mp4", ".webm", ".mov", ".avi", ".mkv", ".gif"])
def test_a_wide_shot_in_any_format_comes_back_framed_as_the_renderer_frames(walk, tmp_path, suffix):
    """The clip filmed from twice the distance at 150x150 and 20 fps, written in each format, comes
    back at 64x64 and 10 fps with the body where the default render has it."""
    config = RenderConfig()
    with Renderer(config) as renderer:
        expected = renderer.render(walk)                                       # (ceil(T / 2), 64, 64, 3)
    with Renderer(replace(config, resolution=150, camera_distance=2 * config.camera_distance)) as renderer:
        wide = renderer.render(walk, stride=1)                                 # (T, 150, 150, 3)
    frames = reference_frames(write_video(tmp_path / f"clip{suffix}", wide, fps=20))
    assert frames.dtype == np.uint8 and frames.shape == (len(walk) // 2, 64, 64, 3)
    (got_top, got_bottom), (top, bottom) = rows(frames), rows(expected[: len(frames)])
    assert np.median(np.abs(got_bottom - bottom)) <= 2 and np.median(np.abs(got_top - top)) <= 2
    _, _, got_centre = figure_rows_and_centres(figure_masks(frames))
    assert np.abs(got_centre - 31.5).max() <= 4                              # followed, as the renderer's camera follows
    assert np.abs(frames.astype(int) - expected[: len(frames)]).mean() < 15


def test_a_gif_written_by_pillow_with_uneven_delays_comes_back_framed_at_the_renderer_rate(walk, tmp_path):
    """Another writer than ours (Pillow), frames 40 and 60 ms apart in turn (20 fps on average)."""
    from PIL import Image
    config = RenderConfig()
    with Renderer(config) as renderer:
        expected = renderer.render(walk)
    with Renderer(replace(config, resolution=150, camera_distance=2 * config.camera_distance)) as renderer:
        wide = renderer.render(walk, stride=1)
    images = [Image.fromarray(frame) for frame in wide]
    path = tmp_path / "pillow.gif"
    images[0].save(path, save_all=True, append_images=images[1:], duration=[40, 60] * (len(images) // 2) + [40] * (len(images) % 2),
                   loop=0)
    frames = reference_frames(path)
    assert frames.shape[1:] == (64, 64, 3) and abs(len(frames) - len(walk) / 2) <= 1      # 10 fps by timestamp
    (got_top, got_bottom), (top, bottom) = rows(frames), rows(expected[: len(frames)])
    assert np.median(np.abs(got_bottom - bottom)) <= 2 and np.median(np.abs(got_top - top)) <= 2


def test_a_wide_video_that_is_not_square_keeps_the_body_upright_and_whole(walk, tmp_path):
    with Renderer(replace(RenderConfig(), resolution=120, camera_distance=7.0)) as renderer:
        square = renderer.render(walk, stride=1)
    backdrop = square[0, 0, 0]
    wide = np.concatenate([np.broadcast_to(backdrop, (len(square), 120, 90, 3)), square,
                           np.broadcast_to(backdrop, (len(square), 120, 31, 3))], axis=2)  # 241 x 120, odd width
    frames = reference_frames(write_video(tmp_path / "wide.mp4", np.ascontiguousarray(wide), fps=20))
    top, bottom = rows(frames)
    framing = renderer_framing(RenderConfig())
    assert np.median(bottom + 1) == pytest.approx(framing.bottom * 64, abs=2)
    assert np.median(bottom - top + 1) == pytest.approx(framing.height * 64, abs=3)


def test_resampling_takes_the_frame_nearest_to_each_output_time():
    frames = np.arange(60)[:, None, None, None] * np.ones((1, 2, 2, 3), np.uint8)  # frame k holds the value k
    for times in (np.arange(60) / 25.0, np.cumsum(np.r_[0, np.random.default_rng(0).uniform(0.02, 0.06, 59)])):
        picked = resample(frames, times, fps=10)[:, 0, 0, 0].astype(int)
        wanted = np.arange(len(picked)) / 10
        assert np.all(np.abs(times[picked] - wanted) <= np.abs(times[:, None] - wanted).min(axis=0) + 1e-12)
        assert len(picked) == int((times[-1] + np.median(np.diff(times))) * 10 + 1e-6)


def moving_square(frames: int, size=(90, 160), side=30, background=None) -> np.ndarray:
    """A dark block crossing the frame: the simplest moving 'figure'."""
    video = np.empty((frames, *size, 3), np.uint8)
    video[:] = (230, 230, 235) if background is None else background
    for t in range(frames):
        left = 10 + t * (size[1] - side - 20) // max(1, frames - 1)
        video[t, 40:40 + side, left:left + side] = (200, 90, 30)
    return video


def test_frame_rates_and_lengths_are_read_from_the_file(tmp_path):
    for fps in (7.0, 24.0, 30000 / 1001):
        frames, times = decode(write_video(tmp_path / f"at{fps:.2f}.mp4", moving_square(int(3 * fps)), fps))
        assert len(frames) == int(3 * fps) and np.allclose(np.diff(times), 1 / fps, atol=2e-3)
    long = write_video(tmp_path / "long.mp4", moving_square(130), fps=10)   # 13 s: the first MAX_SECONDS are read
    assert len(reference_frames(long)) == int(MAX_SECONDS * 10)


def test_on_a_cluttered_background_a_moving_figure_is_found_over_time(tmp_path):
    clutter = np.random.default_rng(0).integers(0, 255, (90, 160, 3), dtype=np.uint8)
    video = moving_square(40, background=clutter)
    masks = figure_masks(video)
    truth = np.abs(video.astype(int) - clutter).max(axis=-1) > 0
    assert (masks & truth).sum() / (masks | truth).sum() > 0.8


def test_bad_files_get_errors_that_say_what_to_do(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        read_style_video(tmp_path / "missing.mp4")
    corrupt = tmp_path / "corrupt.mp4"
    corrupt.write_bytes(np.random.default_rng(0).bytes(5000))
    with pytest.raises(ValueError, match="cannot be (read|decoded).*[Rr]e-encode"):
        read_style_video(corrupt)
    half = tmp_path / "half.mp4"                                               # an interrupted copy: its first 5%
    half.write_bytes(write_video(tmp_path / "whole.mp4", moving_square(60), fps=20).read_bytes()[:2000])
    with pytest.raises(ValueError, match="cannot be (read|decoded)|holds no frames|lasts"):
        read_style_video(half)
    still = write_video(tmp_path / "still.mp4", np.repeat(moving_square(1), 40, axis=0), fps=20)
    with pytest.raises(ValueError, match="still image"):
        read_style_video(still)
    one_frame = write_video(tmp_path / "one.gif", moving_square(1), fps=10)
    with pytest.raises(ValueError, match="still image"):
        read_style_video(one_frame)
    short = write_video(tmp_path / "short.webm", moving_square(10), fps=10)
    with pytest.raises(ValueError, match="lasts 1.0 s; the model needs at least 2 s"):
        read_style_video(short)
    image = tmp_path / "photo.png"
    image.write_bytes(b"\x89PNG\r\n\x1a\n")
    with pytest.raises(ValueError, match="give a video file"):
        read_style_video(image)
    empty_scene = write_video(tmp_path / "empty.mp4", np.stack([np.full((90, 160, 3), v, np.uint8) for v in
                                                                np.linspace(100, 140, 30).astype(np.uint8)]), fps=10)
    with pytest.raises(ValueError, match="no figure found"):
        read_style_video(empty_scene)                                          # the light changes, nobody is there
    with pytest.raises(ValueError, match="cannot write"):
        write_video(tmp_path / "clip.flv", moving_square(5), fps=10)


def test_a_video_file_reaches_both_view_slots_framed_for_the_backbone(walk, tmp_path):
    with Renderer(replace(RenderConfig(), resolution=96)) as renderer:
        clip = write_video(tmp_path / "clip.mp4", renderer.render(walk, stride=1), fps=20)
    views = read_style_video(clip, RenderConfig())
    assert views.shape == (2, len(walk) // 2, 64, 64, 3) and np.array_equal(views[0], views[1])


def test_a_crop_of_the_whole_frame_is_the_frame_and_half_a_pixel_is_the_neighbours_mean():
    frames = np.random.default_rng(0).integers(0, 256, (3, 16, 16, 3)).astype(np.uint8)
    fill, zeros = np.array([10.0, 20.0, 30.0]), np.zeros(3)
    assert np.array_equal(crop_and_resize(frames, 16.0, zeros, zeros, 16, fill), frames)
    shifted = crop_and_resize(frames, 16.0, zeros, zeros + 0.5, 16, fill).astype(int)
    between = (frames[:, :, :-1].astype(int) + frames[:, :, 1:]) / 2
    assert np.abs(shifted[:, :, :-1] - between).max() <= 0.5 + 1e-9                   # rounding only
    assert np.abs(shifted[:, :, -1] - (frames[:, :, -1] + fill) / 2).max() <= 0.5      # half outside: half the fill
