"""config.py: the scales, and an unknown scale's error."""

import pytest

from minivista.config import get_scale


def test_scales_and_unknown_scale(monkeypatch):
    assert get_scale("ci").synth.content_motions < get_scale("small").synth.content_motions
    monkeypatch.setenv("MINIVISTA_SCALE", "ci")
    assert get_scale().name == "ci"
    with pytest.raises(ValueError, match="unknown scale"):
        get_scale("huge")
