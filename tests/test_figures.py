"""figures.py: labels on a crowded scatter cover neither each other nor another point."""

import itertools

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pytest
from matplotlib.transforms import Bbox

from minivista.figures import label_points


def test_labels_of_a_crowded_corner_overlap_no_label_and_no_other_marker():
    points = [(0.375, 0.76), (0.427, 0.76), (0.479, 0.719), (0.438, 0.677), (0.5, 0.625), (0.552, 0.615), (0.604, 0.625)]
    star = (0.719, 0.781)
    figure, axis = plt.subplots(figsize=(6, 4))
    axis.scatter(*zip(*points)); axis.set_xlim(0, 1); axis.set_ylim(0, 1); figure.tight_layout()
    annotations = label_points(axis, points, [f"3way 4.5/{k}" for k in range(len(points))], avoid=[star])
    renderer = figure.canvas.get_renderer()
    boxes = [annotation.get_window_extent(renderer) for annotation in annotations]
    centres = axis.transData.transform(points + [star])
    for first, second in itertools.combinations(boxes, 2):
        assert not first.overlaps(second)
    for index, box in enumerate(boxes):
        for other, (x, y) in enumerate(centres):
            if other != index:
                assert not box.overlaps(Bbox.from_extents(x - 4, y - 4, x + 4, y + 4)), (index, other)
    assert any(tuple(annotation.xyann) != (4, 3) for annotation in annotations)  # the corner is crowded: some moved
    plt.close(figure)


def test_a_label_for_each_point():
    figure, axis = plt.subplots()
    with pytest.raises(ValueError, match="2 labels for 3 points"):
        label_points(axis, [(0, 0), (1, 1), (2, 2)], ["a", "b"])
    plt.close(figure)
