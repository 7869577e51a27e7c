"""Sampled units kept on disk, so that an interrupted `reproduce` resumes where it stopped.

A reproduction samples some 140 units (a run, a guidance, a setting, a seed), each a fraction of a
minute to two minutes on a 2-core CPU. The runs already resume from their checkpoints
(training.py), but a reproduction stopped during its sampling used to sample every unit again: on
2026-12-17 the last run finished training at 75.5 min and the sampling went on to 112.5.

Each unit's scores go to a file of their own, written atomically (atomic_io.py) and named by the
SHA-256 of everything they depend on:

- the weights that sample and score it (the model with its DualAE, and the evaluators), by their bytes;
- the setting's prompts by their bytes: captions and their text vectors, lengths, references' video
  features, the ground truth it is scored against (a relinked world or another text encoder changes them);
- the unit and the evaluation protocol's settings (prompt counts, group size, seeds);
- what changes floating-point results: the device, the thread count, the sampling precision and the
  versions of the libraries;
- the package's own source code, so that an edited sampler or metric samples afresh. A resumed
  reproduction is thus the same code's, on the same weights; no stored file outlives what made it.

Delete the folder (`unit_store_dir` under the artifacts) to sample every unit again.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from .atomic_io import atomic_write_text, cache_key, read_json

PACKAGES = ("minivista", "data_synth")  # the code a unit's scores depend on: the sampler, the metrics, the world


def source_digest(roots: list[Path] | None = None) -> str:
    """SHA-256 of every .py file under `roots` (default: the installed packages), by relative path and bytes."""
    if roots is None:
        roots = [Path(__import__(name).__file__).parent for name in PACKAGES]
    digest = hashlib.sha256()
    for root in roots:
        for path in sorted(root.rglob("*.py")):
            digest.update(f"{root.name}/{path.relative_to(root).as_posix()}\0".encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


def weights_digest(*modules: torch.nn.Module) -> str:
    """16 hex digits naming the weights and buffers of `modules`, in order, by their bytes."""
    tensors = {f"{index}.{name}": tensor for index, module in enumerate(modules) for name, tensor in module.state_dict().items()}
    return cache_key([], 16, tensors=tensors)


def setting_digest(setting, text_encoder) -> str:
    """16 hex digits naming an evaluation setting (evaluation_protocol.Setting) by what it holds."""
    def joined(arrays) -> torch.Tensor:
        return torch.from_numpy(np.concatenate([np.asarray(a, np.float32).ravel() for a in arrays] or [np.zeros(0, np.float32)]))
    references = [r for r in setting.references if r is not None]
    tensors = {"text": text_encoder.encode(setting.texts), "references": joined(r.video_features for r in references),
               "real": joined(setting.real_motions), "prompts": joined(setting.prompt_motions),
               "truth": joined(setting.truth_joints or []),
               "styles": torch.as_tensor(np.asarray([] if setting.style_labels is None else setting.style_labels, np.int64))}
    described = {"texts": setting.texts, "frames": [int(frames) for frames in setting.frames],
                 "references": [None if r is None else [r.name, r.clip_id] for r in setting.references]}
    return cache_key(described, 16, tensors=tensors)


def stored_scores(folder: str | Path, name: str, described: dict, make: Callable[[], dict]) -> dict:
    """The scores of the unit `name` made by `described`: read from `folder` where stored, else made
    by `make()` and stored. Either way they come back through JSON, so a resumed reproduction
    averages exactly the numbers a fresh one does."""
    path = Path(folder) / f"{cache_key(described, 16)}.json"
    if path.exists():
        stored = read_json(path, "a stored sampling unit", "delete it, and the unit is sampled again")
        if stored.get("unit") != name or "scores" not in stored:
            raise ValueError(f"{path} holds {stored.get('unit')!r}, not the scores of {name!r}; delete it, and the unit "
                             "is sampled again")
        return stored["scores"]
    text = json.dumps({"unit": name, "described": described, "scores": make()}, indent=1, sort_keys=True, default=_plain)
    atomic_write_text(path, text + "\n")
    return json.loads(text)["scores"]


def _plain(value):
    """numpy scalars and arrays as the Python numbers and lists JSON holds (NaN stays NaN)."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not a score JSON can hold")
