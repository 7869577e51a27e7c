import numpy as np
import pytest
from PIL import Image

from data_synth import ACTIONS, perform
from minivista.viewing import animate_skeletons, animate_with_video, movie_format


@pytest.fixture(scope="module")
def walk():
    rng = np.random.default_rng(0)
    return perform([("walk", ACTIONS["walk"].sample(rng))], "single", "neutral", rng)[:24]  # (24, 22, 3)


def frames_of(movie) -> list[np.ndarray]:
    return [np.asarray(image.convert("RGB")) for image in movie.images()]


def test_a_movie_plays_at_ten_frames_a_second_as_gif_and_animated_png(walk, tmp_path):
    movie = animate_skeletons([walk, walk], titles=["a", "b"])
    assert movie.frames == 12 and movie.fps == 10  # 20 fps motion, every second frame
    for suffix in (".gif", ".png"):
        path = movie.save(tmp_path / f"walk{suffix}")
        with Image.open(path) as image:
            assert image.n_frames == 12 and image.info["duration"] == 100 and image.info["loop"] == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.gif", "walk.png"]  # no temporary file left
    embedded = movie._repr_png_()  # what a notebook stores: a PNG with an animation control chunk
    assert embedded.startswith(b"\x89PNG") and b"acTL" in embedded[:200]


def test_the_camera_follows_the_body_with_one_scale(walk):
    # Moved by whole floor-grid cells (0.5 m), a motion draws the same frames: each panel is centred on
    # its pelvis, with a fixed size, and the grid slides under it (a pixel or two differ in rounding).
    # Moved by a part of a cell, the floor's lines are drawn elsewhere.
    def changed_pixels(offset):
        moved = np.stack(frames_of(animate_skeletons([walk + np.array(offset)])))
        return (still != moved).any(axis=-1).mean()

    still = np.stack(frames_of(animate_skeletons([walk])))
    assert changed_pixels([5.0, 0.0, -3.5]) < 1e-4
    assert changed_pixels([0.2, 0.0, 0.0]) > 1e-2


def test_bad_motions_paths_and_videos_are_refused_with_a_reason(walk, tmp_path):
    with pytest.raises(ValueError, match=r"\(T, 22, 3\)"):
        animate_skeletons([walk[:, :21]])
    broken = walk.copy()
    broken[3, 4, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        animate_skeletons([broken])
    with pytest.raises(ValueError, match="2 titles for 1 motions"):
        animate_skeletons([walk], titles=["a", "b"])
    with pytest.raises(ValueError, match=".gif or .png"):
        movie_format(tmp_path / "walk.mp4")
    with pytest.raises(ValueError, match="views, T, H, W, 3"):
        animate_with_video(walk, np.zeros((6, 16, 16, 3)), 4)


def test_a_skeleton_beside_its_video_shows_every_video_frame(walk):
    video = np.zeros((2, 6, 16, 16, 3), dtype=np.uint8)
    video[:, :, 4:12, 6:10] = np.arange(6)[None, :, None, None, None] * 40  # a square that brightens frame by frame
    movie = animate_with_video(walk, video, video_stride=4)
    frames = frames_of(movie)
    assert movie.frames == 6 and movie.fps == 5
    assert all((a != b).any() for a, b in zip(frames, frames[1:]))

