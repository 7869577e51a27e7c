"""The world every stage reads, synthetic or real: HumanML3D and SMooDi's 100STYLE linked in place.

Stages 1 and 2 read the scale's world folder (`pipeline.world_dir`):

    world/content/   HumanML3D's layout (new_joint_vecs/, new_joints/, texts/, split files, Mean/Std)
    world/style/     the same layout, plus meta.jsonl: one {id, style, content_code, split} per clip
    world/world.json {"styles": [...]}: the style names, in the order the style heads use

For a synthetic scale `data_synth` writes all of it. For the real datasets `link_world` makes it
without copying data: the folders of arrays and texts become symbolic links to the user's copies,
and only the small files (split lists, statistics, meta.jsonl, world.json) are written. SMooDi's
100STYLE ids read <Style>_<content code>_..., which is where a clip's style and content code come
from. HumanML3D's 263-dim features are read as their first 67 dims (`data.MotionDataset`).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from .config import Scale
from .data import read_meta
from .atomic_io import atomic_write_json, atomic_write_text

LINKED = ("new_joint_vecs", "new_joints", "texts")
COPIED = ("train.txt", "val.txt", "test.txt", "Mean.npy", "Std.npy")
HOW_TO_LINK = ("link your datasets first: python -m minivista link-world --scale {scale} "
               "--humanml3d DIR --style100 DIR (both in HumanML3D's layout)")


def _check_layout(root: Path, name: str, statistics: bool = True) -> None:
    required = ("new_joint_vecs", "new_joints", "train.txt", "test.txt") + (("Mean.npy", "Std.npy") if statistics else ())
    missing = [entry for entry in required if not (root / entry).exists()]
    if missing:
        raise FileNotFoundError(f"{root} is not a dataset in HumanML3D's layout ({name}): it lacks {missing}")


def _link_set(source: Path, target: Path) -> None:
    target.mkdir(parents=True, exist_ok=True)
    for entry in LINKED:
        link = target / entry
        if link.is_symlink() or link.exists():
            if link.is_symlink() and link.resolve() == (source / entry).resolve():
                continue
            raise FileExistsError(f"{link} exists and is not a link to {source / entry}: use an empty world folder")
        if (source / entry).exists():
            os.symlink((source / entry).resolve(), link, target_is_directory=True)
    for entry in COPIED:
        if (source / entry).exists():
            shutil.copyfile(source / entry, target / entry)


def style_of_id(clip_id: str) -> tuple[str, str]:
    """SMooDi's 100STYLE id <Style>_<code>_... -> (style, content code)."""
    parts = clip_id.split("_")
    if len(parts) < 2:
        raise ValueError(f"100STYLE clip id {clip_id!r} does not read <Style>_<content code>_...")
    return parts[0], parts[1]


def link_world(humanml3d: str | Path, style100: str | Path, out: str | Path, styles: list[str] | None = None) -> dict:
    """Make `out` a world over the real datasets (see the module docstring); returns world.json's content.

    `styles` keeps only those styles of 100STYLE (default: every style its ids name).
    """
    humanml3d, style100, out = Path(humanml3d), Path(style100), Path(out)
    _check_layout(humanml3d, "--humanml3d")
    _check_layout(style100, "--style100", statistics=False)
    records = []
    for split in ("train", "val", "test"):
        split_file = style100 / f"{split}.txt"
        for clip_id in split_file.read_text().split() if split_file.exists() else []:
            style, code = style_of_id(clip_id)
            if styles is None or style in styles:
                records.append({"id": clip_id, "style": style, "content_code": code, "split": split})
    if not records:
        raise ValueError(f"no 100STYLE clip of the styles {styles} in {style100}'s split files")
    names = styles or sorted({r["style"] for r in records})
    _link_set(humanml3d, out / "content")
    _link_set(style100, out / "style")
    for name in ("Mean.npy", "Std.npy"):  # one feature space: HumanML3D's statistics where 100STYLE has none
        if not (out / "style" / name).exists():
            shutil.copyfile(humanml3d / name, out / "style" / name)
    if styles is not None:  # the split files list only the kept styles, so every reader agrees
        for split in ("train", "val", "test"):
            atomic_write_text(out / "style" / f"{split}.txt", "".join(f"{r['id']}\n" for r in records if r["split"] == split))
    atomic_write_text(out / "style" / "meta.jsonl", "".join(json.dumps(r) + "\n" for r in records))
    summary = {"real": True, "styles": names, "humanml3d": str(humanml3d.resolve()), "style100": str(style100.resolve()),
               "counts": {"style": len(records)}}
    atomic_write_json(out / "world.json", summary)  # written last: its presence means the link finished
    return summary


def prepare_world(world: Path, scale: Scale) -> Path:
    """The scale's `world` folder: built when synthetic, checked when real (with what to do if not there)."""
    world = Path(world)
    if scale.synthetic:
        from data_synth import build_datasets
        build_datasets(world, scale)
        return world
    summary_path = world / "world.json"
    if not summary_path.exists():
        raise FileNotFoundError(f"the {scale.name!r} scale reads real datasets and {world} has none: "
                                + HOW_TO_LINK.format(scale=scale.name))
    styles = json.loads(summary_path.read_text()).get("styles")
    if not styles:
        raise ValueError(f"{summary_path} names no styles: " + HOW_TO_LINK.format(scale=scale.name))
    _check_layout(world / "content", "content")
    _check_layout(world / "style", "style")
    read_meta(world / "style")
    return world
