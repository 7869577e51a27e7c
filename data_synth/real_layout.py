"""A stand-in for the real datasets: a synthetic world's content and style sets written the way
HumanML3D and SMooDi's 100STYLE release lay theirs out, so that the paper scale's data path
(`link-world`, the 263-dim loaders, renders of `new_joints/`) can run end to end without them.

    python -m data_synth.real_layout --world WORLD --out DIR      # DIR/HumanML3D and DIR/100STYLE

HumanML3D's 263 dims a frame (its motion_representation notebook), T - 1 frames from T poses:

    [0:4]     root: rotation velocity about Y, X/Z velocity in the facing frame, height
    [4:67]    joints 1..21 relative to the root, in the facing frame (ric)
    [67:193]  joints 1..21's rotations, continuous 6D: the first two columns of each matrix (rot)
    [193:259] joints 0..21's velocities in the facing frame (local velocity)
    [259:263] foot contacts: left ankle, left toe, right ankle, right toe

minivista reads dims 0:67 (MARDM's); the stand-in copies them from the world. The velocities and
contacts are computed from the world's joints as HumanML3D computes them (a foot is in contact
where its squared displacement over a frame is under 0.002 m²); the last frame repeats the one
before it, since the world keeps T - 1 poses. HumanML3D's rotations come from inverse kinematics
along each chain; the stand-in gives each joint the rotation that turns its rest bone direction
into its bone's direction (the swing, no twist): a rotation of the right form, and nothing here
reads them. HumanML3D's ids are numbers (000000, ...); 100STYLE's read <Style>_<code>_..., as the
world's already do; 100STYLE brings no Mean.npy or Std.npy, as in SMooDi's release.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import numpy as np
import torch

from minivista.atomic_io import atomic_save_npy, atomic_write_text
from minivista.data import read_meta
from minivista.motion import facing_angles, rotate_y
from minivista.skeleton import FOOT_JOINTS_LEFT, FOOT_JOINTS_RIGHT, OFFSET_DIRECTIONS, PARENTS

HUMANML3D_DIM = 263
CONTACT_THRESHOLD = 0.002  # m² of squared displacement in a frame (HumanML3D's foot_detect)
SPLITS = ("train", "val", "test")


def _in_facing_frame(vectors: np.ndarray, facing: np.ndarray) -> np.ndarray:
    """(T, J, 3) world vectors turned about Y by each frame's facing angle (T,), as the ric dims are."""
    return rotate_y(torch.from_numpy(vectors), torch.from_numpy(facing)[:, None]).numpy()


def _swing(rest: np.ndarray, bone: np.ndarray) -> np.ndarray:
    """(J, 3) unit rest directions and (T, J, 3) bones -> (T, J, 3, 3): the least rotation from one to the other."""
    target = bone / np.maximum(np.linalg.norm(bone, axis=-1, keepdims=True), 1e-8)
    source = np.broadcast_to(rest, target.shape)
    axis = np.cross(source, target)
    sine, cosine = np.linalg.norm(axis, axis=-1), np.sum(source * target, axis=-1)
    axis = axis / np.maximum(sine, 1e-8)[..., None]
    cross = np.zeros(target.shape + (3,))
    cross[..., 0, 1], cross[..., 0, 2], cross[..., 1, 2] = -axis[..., 2], axis[..., 1], -axis[..., 0]
    cross = cross - np.swapaxes(cross, -1, -2)                                      # [axis]_x
    eye = np.broadcast_to(np.eye(3), cross.shape)
    return eye + sine[..., None, None] * cross + (1 - cosine)[..., None, None] * cross @ cross   # Rodrigues


def features_263(features_67: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """(T, 67) MARDM features and the (T, 22, 3) poses they describe -> (T, 263) in HumanML3D's layout."""
    facing = facing_angles(joints.astype(np.float64)).numpy()                            # (T,)
    local = _in_facing_frame(joints - joints[:, :1] * np.array([1, 0, 1]), facing)         # (T, 22, 3)
    bones = local[:, 1:] - local[:, list(PARENTS[1:])]                                    # (T, 21, 3)
    rest = OFFSET_DIRECTIONS[1:] / np.linalg.norm(OFFSET_DIRECTIONS[1:], axis=-1, keepdims=True)
    rotation = _swing(rest, bones)                                                        # (T, 21, 3, 3)
    rotation_6d = np.concatenate([rotation[..., :, 0], rotation[..., :, 1]], axis=-1)     # (T, 21, 6)
    step = np.concatenate([joints[1:] - joints[:-1], joints[-1:] - joints[-2:-1]])        # (T, 22, 3)
    velocity = _in_facing_frame(step, facing)
    feet = list(FOOT_JOINTS_LEFT + FOOT_JOINTS_RIGHT)
    contact = (np.sum(step[:, feet] ** 2, axis=-1) < CONTACT_THRESHOLD).astype(np.float32)  # (T, 4)
    out = np.concatenate([features_67, rotation_6d.reshape(len(joints), -1), velocity.reshape(len(joints), -1), contact], axis=-1)
    assert out.shape[-1] == HUMANML3D_DIM
    return out.astype(np.float32)


def _write_set(source: Path, target: Path, renamed: dict[str, str], statistics: bool) -> None:
    for folder in ("new_joint_vecs", "new_joints", "texts"):
        (target / folder).mkdir(parents=True, exist_ok=True)
    train = []
    for old, new in renamed.items():
        joints = np.load(source / "new_joints" / f"{old}.npy")
        features = features_263(np.load(source / "new_joint_vecs" / f"{old}.npy"), joints)
        atomic_save_npy(target / "new_joint_vecs" / f"{new}.npy", features)
        atomic_save_npy(target / "new_joints" / f"{new}.npy", joints.astype(np.float32))
        shutil.copyfile(source / "texts" / f"{old}.txt", target / "texts" / f"{new}.txt")
        train.append(features)
    for split in SPLITS:
        ids = (source / f"{split}.txt").read_text().split()
        atomic_write_text(target / f"{split}.txt", "".join(f"{renamed[i]}\n" for i in ids if i in renamed))
    if statistics:  # HumanML3D's Mean/Std: the world's for dims 0:67, over all frames for the rest
        frames = np.concatenate(train)
        mean, std = frames.mean(axis=0), frames.std(axis=0) + 1e-6
        mean[:67], std[:67] = np.load(source / "Mean.npy"), np.load(source / "Std.npy")
        atomic_save_npy(target / "Mean.npy", mean.astype(np.float32))
        atomic_save_npy(target / "Std.npy", std.astype(np.float32))


def write_real_layout(world: str | Path, out: str | Path) -> tuple[Path, Path]:
    """The world's content set as out/HumanML3D and its style set as out/100STYLE; returns both folders."""
    world, out = Path(world), Path(out)
    content = [record["id"] for record in read_meta(world / "content")]
    style = [record["id"] for record in read_meta(world / "style")]
    humanml3d, style100 = out / "HumanML3D", out / "100STYLE"
    _write_set(world / "content", humanml3d, {clip: f"{k:06d}" for k, clip in enumerate(content)}, statistics=True)
    _write_set(world / "style", style100, {clip: clip for clip in style}, statistics=False)
    return humanml3d, style100


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m data_synth.real_layout", description=__doc__.split("\n\n")[0])
    parser.add_argument("--world", required=True, help="a synthetic world (python -m data_synth --out WORLD)")
    parser.add_argument("--out", required=True, help="where HumanML3D/ and 100STYLE/ go")
    args = parser.parse_args(argv)
    for folder in write_real_layout(args.world, args.out):
        print(folder)


if __name__ == "__main__":
    main()
