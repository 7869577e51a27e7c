"""Rendering motions to small videos with pyvista: a capsule body, two views, a following camera.

The body is built once with trimesh: a capsule per bone and spheres for the head, hands and feet,
all in one mesh. Every vertex belongs to one bone and has fixed coordinates in that bone's frame,
so posing a frame is one batched rotation of all vertices; the renderer writes the new positions
into the mesh's points array in place and marks it modified (assigning a new array per frame
costs about 4x more). One off-screen Plotter is reused for every frame and clip; multisampling is
off, which at 64x64 is the difference between ~2.4 ms and ~0.6 ms per frame.

Views: `front` looks at the character's front (from +Z, where it faces at frame 0) and `left` at
its left side (from +X). The camera keeps its direction and height and follows the root over the
floor, so turning and jumping stay visible. Output: uint8 arrays (T, H, W, 3).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .config import RenderConfig
from .data import read_meta
from .atomic_io import atomic_save_npz, atomic_write_json
from .skeleton import NUM_JOINTS, PARENTS, rest_joints

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")  # headless, before VTK loads
# Mesa's llvmpipe on one thread is faster than on several for 64x64 frames (1190 vs 950 fps here).
os.environ.setdefault("LP_NUM_THREADS", "1")

VIEWS = ("front", "left")
VIEW_DIRECTIONS = {"front": np.array([0.0, 0.0, 1.0]), "left": np.array([1.0, 0.0, 0.0])}
SPHERES = {15: 2.2, 20: 1.3, 21: 1.3, 10: 1.2, 11: 1.2}  # head, hands, feet: radius in limb radii
LOOK_AT_HEIGHT = 0.95  # m, the camera aims at this height above the root's floor point


# ---------------------------------------------------------------------------------------------
# The capsule body
# ---------------------------------------------------------------------------------------------

class CapsuleBody:
    """One mesh of 21 capsules and 5 spheres; `pose` places it for any number of frames at once.

    Every capsule is the same unit capsule (axis +Z, cylinder from z = 0 to 1), every sphere the
    same unit icosphere, so a vertex is a fixed 5-vector l = (x, y, fraction, extra, 1) and its
    position is M_b @ l with one 3x5 matrix per bone and frame: M_b = [side_a, side_b, axis,
    unit axis, start]. Posing is then a dense matrix product, not a per-vertex gather.
    """

    def __init__(self, limb_radius: float):
        import trimesh

        capsule = trimesh.creation.capsule(height=1.0, radius=limb_radius, count=[8, 8])
        z = np.asarray(capsule.vertices)[:, 2]
        self.capsule_local = np.stack([
            capsule.vertices[:, 0], capsule.vertices[:, 1], np.clip(z + 0.5, 0, 1),
            np.where(z < -0.5, z + 0.5, 0) + np.where(z > 0.5, z - 0.5, 0), np.ones_like(z)], axis=-1)  # (Vc, 5)
        sphere = trimesh.creation.icosphere(subdivisions=1, radius=1.0)
        self.sphere_local = np.concatenate([np.asarray(sphere.vertices), np.ones((len(sphere.vertices), 1))], axis=-1)  # (Vs, 4)
        self.children = np.arange(1, NUM_JOINTS)
        self.parents = np.asarray(PARENTS)[1:]
        self.sphere_joints = np.array(list(SPHERES))
        self.sphere_radii = np.array(list(SPHERES.values())) * limb_radius
        faces, offset = [], 0
        for _ in self.children:
            faces.append(np.asarray(capsule.faces) + offset)
            offset += len(capsule.vertices)
        for _ in self.sphere_joints:
            faces.append(np.asarray(sphere.faces) + offset)
            offset += len(sphere.vertices)
        self.faces = np.concatenate(faces)                                        # (F, 3)
        self.num_vertices = offset

    def pose(self, joints: np.ndarray) -> np.ndarray:
        """(T, 22, 3) joints -> (T, V, 3) vertex positions."""
        start, end = joints[:, self.parents], joints[:, self.children]             # (T, 21, 3)
        axis = end - start
        unit = axis / np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-9)
        # Any two directions across the bone will do: a capsule looks the same when twisted.
        helper = np.where(np.abs(unit[..., 1:2]) < 0.9, np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]))
        side_a = np.cross(helper, unit)
        side_a /= np.linalg.norm(side_a, axis=-1, keepdims=True)
        side_b = np.cross(unit, side_a)
        frames = np.stack([side_a, side_b, axis, unit, start], axis=-1)           # (T, 21, 3, 5)
        capsules = np.einsum("tbik,vk->tbvi", frames, self.capsule_local)         # (T, 21, Vc, 3)
        centres = joints[:, self.sphere_joints]                                    # (T, 5, 3)
        spheres = (self.sphere_radii[None, :, None, None] * self.sphere_local[None, None, :, :3]
                   + centres[:, :, None, :])                                       # (T, 5, Vs, 3)
        frames_count = len(joints)
        return np.concatenate([capsules.reshape(frames_count, -1, 3), spheres.reshape(frames_count, -1, 3)], axis=1)

    def rest_vertices(self) -> np.ndarray:
        return self.pose(rest_joints()[None])[0]


# ---------------------------------------------------------------------------------------------
# The renderer
# ---------------------------------------------------------------------------------------------

class Renderer:
    """One off-screen Plotter, reused for every frame. Use as a context manager or call close()."""

    def __init__(self, config: RenderConfig | None = None):
        import pyvista as pv
        from vtkmodules.vtkCommonCore import vtkUnsignedCharArray

        self.config = config or RenderConfig()
        self.body = CapsuleBody(self.config.limb_radius)
        size = self.config.resolution
        # One fixed light in the scene (not the 5-light kit that follows the camera): the same
        # lighting for every view and frame, and a cheaper shader.
        self.plotter = pv.Plotter(off_screen=True, window_size=(size, size), lighting="none")
        self.plotter.add_light(pv.Light(position=(2.0, 4.0, 3.0), focal_point=(0, 0, 0), light_type="scene light", intensity=1.0))
        self.plotter.ren_win.SetMultiSamples(0)
        self.plotter.set_background(self.config.background)
        faces = np.concatenate([np.full((len(self.body.faces), 1), 3), self.body.faces], axis=1).ravel()
        self.mesh = pv.PolyData(self.body.rest_vertices(), faces)
        self.plotter.add_mesh(self.mesh, color=self.config.body_color, ambient=0.35, diffuse=0.75)
        self.points = self.mesh.points  # a view on VTK's array: written in place each frame
        self.plotter.render()
        self._pixels = vtkUnsignedCharArray()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        self.plotter.close()

    def _check(self, joints: np.ndarray) -> np.ndarray:
        joints = np.asarray(joints, dtype=np.float64)
        if joints.ndim != 3 or joints.shape[1:] != (NUM_JOINTS, 3):
            raise ValueError(f"joints must be (T, {NUM_JOINTS}, 3), got {joints.shape}")
        if not np.isfinite(joints).all():
            raise ValueError("joints contain NaN or infinite values; nothing to render")
        return joints

    def render(self, joints: np.ndarray, view: str = "front", stride: int | None = None,
               azimuth: float | np.ndarray = 0.0) -> np.ndarray:
        """(T, 22, 3) joints -> (ceil(T / stride), H, W, 3) uint8 frames of one view.

        `azimuth` (degrees, one value or one per rendered frame) turns the camera about the body's
        vertical axis away from the view's direction: 0 is the training renders' camera; a value
        that changes over the frames is a camera circling the body (domain_shift.py)."""
        from vtkmodules.util.numpy_support import vtk_to_numpy

        if view not in VIEW_DIRECTIONS:
            raise ValueError(f"unknown view {view!r}; choose one of {VIEWS}")
        joints = self._check(joints)[:: stride or self.config.frame_stride]
        size, camera = self.config.resolution, self.plotter.renderer.GetActiveCamera()
        vertices = self.body.pose(joints)                                          # (T, V, 3)
        frames = np.empty((len(joints), size, size, 3), dtype=np.uint8)
        turn = np.radians(np.broadcast_to(np.asarray(azimuth, dtype=np.float64), (len(joints),)))
        x, _, z = VIEW_DIRECTIONS[view]
        offsets = self.config.camera_distance * np.stack(
            [x * np.cos(turn) + z * np.sin(turn), np.zeros_like(turn), z * np.cos(turn) - x * np.sin(turn)], axis=-1)  # (T, 3)
        window = self.plotter.ren_win
        for t in range(len(joints)):
            self.points[:] = vertices[t]
            self.mesh.GetPoints().Modified()
            focus = np.array([joints[t, 0, 0], LOOK_AT_HEIGHT, joints[t, 0, 2]])
            camera.SetFocalPoint(*focus)
            camera.SetPosition(*(focus + offsets[t] + np.array([0.0, self.config.camera_height - LOOK_AT_HEIGHT, 0.0])))
            camera.SetViewUp(0.0, 1.0, 0.0)
            window.Render()
            window.GetPixelData(0, 0, size - 1, size - 1, 1, self._pixels, 0)
            # VTK's rows start at the bottom of the image.
            frames[t] = vtk_to_numpy(self._pixels).reshape(size, size, 3)[::-1]
        return frames

    def render_views(self, joints: np.ndarray, stride: int | None = None) -> np.ndarray:
        """Both views: (2, T', H, W, 3), front then left."""
        return np.stack([self.render(joints, view, stride) for view in VIEWS])


# ---------------------------------------------------------------------------------------------
# The style set's videos on disk
# ---------------------------------------------------------------------------------------------

def video_path(video_dir: str | Path, clip_id: str) -> Path:
    return Path(video_dir) / f"{clip_id}.npz"


def load_video(video_dir: str | Path, clip_id: str) -> np.ndarray:
    """(2, T', H, W, 3) uint8: front and left views of one clip."""
    path = video_path(video_dir, clip_id)
    try:
        with np.load(path) as archive:
            return archive["frames"]
    except FileNotFoundError:
        raise FileNotFoundError(f"no video for {clip_id} in {video_dir}: run render_dataset first "
                                "(python -m minivista features renders what is missing)") from None
    except (ValueError, KeyError, OSError) as error:
        raise ValueError(f"{path} is corrupt ({error}); delete it and render again") from None


def render_dataset(dataset_dir: str | Path, video_dir: str | Path, config: RenderConfig | None = None,
                   ids: list[str] | None = None, progress: bool = False) -> dict:
    """Render both views of every clip of a dataset (or of `ids`), one compressed .npz per clip.

    Resumable: clips already on disk are skipped. Atomic: each file appears whole or not at all.
    The folder's render.json records the config; a folder made with another config is refused.
    """
    config = config or RenderConfig()
    dataset_dir, video_dir = Path(dataset_dir), Path(video_dir)
    settings = json.loads(json.dumps(asdict(config)))
    settings_path = video_dir / "render.json"
    if settings_path.exists():
        existing = json.loads(settings_path.read_text())
        if existing != settings:
            raise ValueError(f"{video_dir} holds renders made with another config ({existing}); "
                             "use another folder or delete this one")
    else:
        atomic_write_json(settings_path, settings)
    if ids is None:
        ids = [record["id"] for record in read_meta(dataset_dir)]
    todo = [clip_id for clip_id in ids if not video_path(video_dir, clip_id).exists()]
    start, frames = time.perf_counter(), 0
    iterator = todo
    if progress:
        from tqdm.auto import tqdm
        iterator = tqdm(todo, desc="rendering", unit="clip")
    with Renderer(config) as renderer:
        for clip_id in iterator:
            joints = np.load(dataset_dir / "new_joints" / f"{clip_id}.npy")
            views = renderer.render_views(joints)
            frames += views.shape[0] * views.shape[1]
            atomic_save_npz(video_path(video_dir, clip_id), frames=views, stride=np.int64(config.frame_stride))
    seconds = time.perf_counter() - start
    return {"rendered": len(todo), "skipped": len(ids) - len(todo), "frames": frames,
            "seconds": round(seconds, 2), "fps": round(frames / seconds, 1) if frames else None}
