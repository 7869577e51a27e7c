"""Artifacts on disk: atomic writes, and the one key that names a cached artifact by what made it.

Every artifact goes to a temporary file in its folder, then is renamed.

A rename within one file system is atomic, so a reader sees either the old file or the whole new
one, never half a file, even if the writer is killed in the middle. The file gets the permissions
an ordinary `open` would give it (0666 less the umask), not mkstemp's private 0600.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
from dataclasses import asdict
from pathlib import Path

import numpy as np


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "wb") as file:
            file.write(data)
            file.flush()
            os.fsync(file.fileno())
        os.chmod(temporary, 0o666 & ~_umask())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)  # reading the umask sets it; put it straight back
    os.umask(mask)
    return mask


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, value) -> Path:
    return atomic_write_text(path, json.dumps(value, indent=2, sort_keys=True) + "\n")


def read_json(path: str | Path, what: str, remedy: str):
    """The JSON in `path`, or a ValueError that names what it should have been and what to do, for
    a file that is not valid JSON (a half-written or hand-edited one)."""
    try:
        return json.loads(Path(path).read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{path} is not {what} (not valid JSON: {error}); {remedy}") from error


def json_ready(value):
    """`value` with numpy scalars as Python numbers and NaN or infinity as None: strict JSON has no NaN."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None  # a value that could not be measured is null
    return value


def atomic_save_npy(path: str | Path, array: np.ndarray) -> Path:
    buffer = io.BytesIO()
    np.save(buffer, np.asarray(array))
    return atomic_write_bytes(path, buffer.getvalue())


def atomic_save_npz(path: str | Path, **arrays: np.ndarray) -> Path:
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return atomic_write_bytes(path, buffer.getvalue())


def atomic_torch_save(path: str | Path, value) -> Path:
    import torch

    buffer = io.BytesIO()
    torch.save(value, buffer)
    return atomic_write_bytes(path, buffer.getvalue())


def described(config, later_fields: tuple[str, ...]) -> dict:
    """A config as a run records it (JSON types). The `later_fields` came after the first runs; at
    their defaults they are left out, so those runs keep their names and resume."""
    description = json.loads(json.dumps(asdict(config)))
    for name in later_fields:
        if getattr(config, name) == getattr(type(config), name):
            del description[name]
    return description


def cache_key(described, digits: int, sort_keys: bool = True, tensors: dict | None = None) -> str:
    """`digits` hex digits of the SHA-256 of a JSON description, and of named tensors' bytes where given.

    Every cache (features, runs, evaluators, classifiers, caption embeddings) is named this way, so a
    changed config, split or weight builds afresh instead of reading a stale file."""
    digest = hashlib.sha256(json.dumps(described, sort_keys=sort_keys).encode())
    for name, tensor in sorted((tensors or {}).items()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()[:digits]
