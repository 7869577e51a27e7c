"""The synthetic world that stands in for HumanML3D and the rendered 100STYLE videos."""

from .actions import ACTIONS
from .styles import PAPER_STYLES, STYLE_NAMES, apply_style
from .world import STYLE_CODES, build_datasets, perform, sample_content

__all__ = ["ACTIONS", "PAPER_STYLES", "STYLE_CODES", "STYLE_NAMES", "apply_style", "build_datasets", "perform", "sample_content"]
