"""Placement of the Remesh tab's landmark labels (issue 25 item 17): beside their points, never
over a scale bar, inside the view, apart from each other where there is room."""

import numpy as np

from app.render.remesh_view import _hits, place_labels

VIEW = (800.0, 600.0)
BAR = (240.0, 10.0, 560.0, 70.0)                  # a scale bar at the bottom centre


def test_labels_stay_beside_their_points():
    anchors = np.array([[100.0, 400.0], [300.0, 300.0]])
    sizes = np.array([[80.0, 16.0], [90.0, 16.0]])
    boxes = place_labels(anchors, sizes, [BAR], VIEW, gap=4)
    assert boxes[0] == (104.0, 404.0, 184.0, 420.0)     # right-above the point
    assert boxes[1] == (304.0, 304.0, 394.0, 320.0)


def test_a_point_under_the_bar_gets_its_label_above_it():
    anchors = np.array([[400.0, 40.0], [410.0, 30.0], [390.0, 75.0]])   # all on the bar
    sizes = np.full((3, 2), [80.0, 16.0])
    boxes = place_labels(anchors, sizes, [BAR], VIEW, gap=4)
    for b in boxes:
        assert not _hits(b, [BAR])
        assert 0 <= b[0] and b[2] <= VIEW[0] and 0 <= b[1] and b[3] <= VIEW[1]
    for i in range(3):                                   # and apart from each other
        assert not _hits(boxes[i], boxes[:i] + boxes[i + 1:])
    assert max(b[1] for b in boxes) < 140                # close above the bar, not far away


def test_labels_stay_inside_the_view():
    anchors = np.array([[795.0, 595.0], [2.0, 3.0]])
    sizes = np.full((2, 2), [80.0, 16.0])
    for b in place_labels(anchors, sizes, [], VIEW):
        assert 0 <= b[0] and b[2] <= VIEW[0] and 0 <= b[1] and b[3] <= VIEW[1]


def test_crowded_labels_move_apart():
    anchors = np.array([[400.0, 300.0], [402.0, 301.0], [401.0, 299.0], [399.0, 302.0]])
    sizes = np.full((4, 2), [60.0, 14.0])
    boxes = place_labels(anchors, sizes, [], VIEW)
    for i in range(4):
        assert not _hits(boxes[i], boxes[:i] + boxes[i + 1:])
