"""minivista: a notebook-first reference implementation of VISTA (Video-Injected Stylized Text-to-Animation)."""

from .config import Scale, artifact_dir, get_scale, video_dir, world_dir

__all__ = ["Scale", "artifact_dir", "get_scale", "video_dir", "world_dir"]
