"""atomic_io.py: atomic writes leave no half file and keep the umask's permissions; JSON without NaN; cache keys."""

import os

import numpy as np
import pytest

import torch

from minivista.atomic_io import atomic_write_bytes, cache_key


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


def test_json_ready_writes_an_unmeasurable_value_as_null():
    from minivista.atomic_io import json_ready
    assert json_ready({"trend": np.float64("nan"), "rows": [np.float32(0.5), float("inf")]}) == {"trend": None, "rows": [0.5, None]}


def test_a_cache_key_changes_with_what_it_describes_and_with_the_weights():
    described = {"steps": 10, "lr": 1e-3}
    assert cache_key(described, 8) == cache_key({"lr": 1e-3, "steps": 10}, 8)       # sorted keys: order is not content
    assert cache_key(described, 8) != cache_key({**described, "steps": 11}, 8)
    assert len(cache_key(described, 12)) == 12 and cache_key(described, 12).startswith(cache_key(described, 8))
    weights = {"w": torch.zeros(3)}
    assert cache_key(described, 16, tensors=weights) != cache_key(described, 16)
    assert cache_key(described, 16, tensors=weights) != cache_key(described, 16, tensors={"w": torch.ones(3)})
