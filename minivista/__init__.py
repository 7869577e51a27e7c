"""minivista: a notebook-first reference implementation of VISTA (Video-Injected Stylized Text-to-Animation).

Where each artifact of a scale is built, and in what order: `minivista.pipeline`.
"""

from .config import Scale, get_scale

__all__ = ["Scale", "get_scale"]
