"""Labels on a scatter plot that neither cover each other nor another point.

The content–style planes of notebooks 08 and 10 put up to ten operating points in one corner, each
named by its guidance. A label always placed up and to the right lands on its neighbour's label or
marker there, so each label takes the first of a few places around its point (right, then below,
left, higher, lower) whose box, measured in pixels by the figure's renderer, overlaps no label
already placed and no other point's marker. Call it after the axes' limits and the figure's layout
are final: both move the points' pixel positions.
"""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.transforms import Bbox

# Offsets (points) from a point to its label's corner: to the right first, then below, to the left, further out.
OFFSETS = ((4, 3), (4, -10), (-4, 3), (-4, -10), (4, 12), (4, -19), (-4, 12), (-4, -19))


def label_points(axis: Axes, points, labels: list[str], avoid=(), fontsize: float = 7, marker_radius: float = 4.0) -> list:
    """Annotate each (x, y) of `points` (N, 2) in data coordinates with its label; returns the annotations.

    `avoid`: more (x, y) that carry no label but whose markers no label may cover (a ground-truth star).
    Where no place is free the label goes to the first one (right, up), so every point keeps its name.
    `marker_radius` (pixels) is the half-width of the box a marker occupies.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(labels) != len(points):
        raise ValueError(f"{len(labels)} labels for {len(points)} points")
    renderer = axis.figure.canvas.get_renderer()
    centres = axis.transData.transform(np.concatenate([points, np.asarray(avoid, dtype=float).reshape(-1, 2)]))  # pixels
    markers = [Bbox.from_extents(x - marker_radius, y - marker_radius, x + marker_radius, y + marker_radius) for x, y in centres]
    placed, annotations = [], []

    def annotate(point, label, offset):
        annotation = axis.annotate(label, point, xytext=offset, textcoords="offset points", fontsize=fontsize,
                                   ha="left" if offset[0] > 0 else "right")
        return annotation, annotation.get_window_extent(renderer)
    for index, (point, label) in enumerate(zip(points, labels)):
        others = placed + markers[:index] + markers[index + 1:]
        for offset in OFFSETS:
            annotation, box = annotate(point, label, offset)
            if not any(box.overlaps(other) for other in others):
                break
            annotation.remove()
        else:                                                               # nowhere free: the first place
            annotation, box = annotate(point, label, OFFSETS[0])
        annotations.append(annotation)
        placed.append(box)
    return annotations
