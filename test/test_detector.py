"""Detector on a synthetic Darknet network whose detections are painted into the image.

The network (64x64 input, one 8x8 stride-8 convolution, one YOLO layer with one anchor and 3
classes) averages each 8x8 cell of the resized image: objectness follows the red channel, the
person class (0) the green one, class 1 the blue one. A cell painted (R, G, B) = (255, 255, 0)
is a sure person whose box is centred on the cell and sized by the anchor; a dimmer red gives a
lower score. So expected boxes, scores and classes are known exactly.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from perception import darknet
from perception.detector import DetectorConfig, PersonDetector

SIZE, GRID, CLASSES = 64, 8, 3
ANCHOR = (16, 8)  # px at the 64x64 input: 2 cells wide, 1 cell high
IMAGE_W, IMAGE_H = 640, 480
CELL_W, CELL_H = IMAGE_W / GRID, IMAGE_H / GRID

CFG = f"""[net]
width={SIZE}
height={SIZE}
channels=3

[convolutional]
filters={5 + CLASSES}
size=8
stride=8
pad=0
activation=linear

[yolo]
mask=0
anchors={ANCHOR[0]},{ANCHOR[1]}
classes={CLASSES}
num=1
"""


def sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


@pytest.fixture(scope="module")
def net_files(tmp_path_factory):
    root = tmp_path_factory.mktemp("synthetic_darknet")
    cfg, weights = root / "blob.cfg", root / "blob.weights"
    cfg.write_text(CFG)
    kernel = np.zeros((5 + CLASSES, 3, 8, 8), np.float32)
    biases = np.zeros(5 + CLASSES, np.float32)
    # logit = 20 x (mean of the channel over the cell) - 10: +10 when full, -10 when empty.
    for row, channel in ((4, 0), (5, 1), (6, 2)):
        kernel[row, channel] = 20.0 / 64.0
        biases[row] = -10.0
    biases[7] = -10.0  # class 2 never fires
    darknet.write_weights(darknet.parse_cfg(CFG), weights, conv_values={0: (kernel, biases)})
    return cfg, weights


def detector(net_files, **overrides) -> PersonDetector:
    cfg, weights = net_files
    fields = dict(model=str(cfg), weights=str(weights), input_width=SIZE, input_height=SIZE,
                  confidence_threshold=0.5, nms_threshold=0.45)
    fields.update(overrides)
    return PersonDetector(DetectorConfig(**fields))


def paint(cells: dict[tuple[int, int], tuple[int, int, int]]) -> np.ndarray:
    image = np.zeros((IMAGE_H, IMAGE_W, 3), np.uint8)
    for (row, col), colour in cells.items():
        image[int(row * CELL_H):int((row + 1) * CELL_H), int(col * CELL_W):int((col + 1) * CELL_W)] = colour
    return image


def expected_box(row: int, col: int) -> np.ndarray:
    """The cell's box in image pixels: centred on the cell, the anchor's size scaled to the image."""
    w, h = ANCHOR[0] / SIZE * IMAGE_W, ANCHOR[1] / SIZE * IMAGE_H
    cx, cy = (col + 0.5) * CELL_W, (row + 0.5) * CELL_H
    return np.array([cx - w / 2, cy - h / 2, w, h])


PERSON, OTHER = (255, 255, 0), (255, 0, 255)


def test_output_shapes_and_box_scaling(net_files):
    result = detector(net_files).detect(paint({(2, 3): PERSON}))
    assert result.tlwh.shape == (1, 4) and result.confidence.shape == (1,)
    np.testing.assert_allclose(result.tlwh[0], expected_box(2, 3), atol=0.5)
    assert result.confidence[0] == pytest.approx(1.0, abs=1e-3)
    assert result.feature_map is None


def test_scaling_follows_the_image_size(net_files):
    """No letterbox: the same cell of a 320x240 image gives a box half the size."""
    image = paint({(2, 3): PERSON})[::2, ::2]
    result = detector(net_files).detect(np.ascontiguousarray(image))
    np.testing.assert_allclose(result.tlwh[0], expected_box(2, 3) / 2.0, atol=0.5)


def test_only_the_person_class_is_kept(net_files):
    result = detector(net_files).detect(paint({(1, 1): PERSON, (5, 5): OTHER}))
    assert len(result) == 1
    np.testing.assert_allclose(result.tlwh[0], expected_box(1, 1), atol=0.5)
    other = detector(net_files, person_class=1).detect(paint({(1, 1): PERSON, (5, 5): OTHER}))
    np.testing.assert_allclose(other.tlwh[0], expected_box(5, 5), atol=0.5)


def test_confidence_threshold(net_files):
    # Red 140 / 255: objectness sigmoid(20 x 0.549 - 10) = 0.73.
    image = paint({(1, 1): PERSON, (5, 1): (140, 255, 0)})
    score = sigmoid(20.0 * 140.0 / 255.0 - 10.0) * sigmoid(10.0)
    low = detector(net_files, confidence_threshold=0.5).detect(image)
    assert len(low) == 2 and low.confidence[1] == pytest.approx(score, abs=0.01)
    assert len(detector(net_files, confidence_threshold=0.8).detect(image)) == 1


def test_nms_keeps_the_best_of_overlapping_boxes(net_files):
    """Neighbouring cells give boxes two cells wide, one apart: IoU 1/3."""
    image = paint({(3, 3): PERSON, (3, 4): (200, 255, 0)})
    suppressed = detector(net_files, nms_threshold=0.3).detect(image)
    assert len(suppressed) == 1
    np.testing.assert_allclose(suppressed.tlwh[0], expected_box(3, 3), atol=0.5)
    kept = detector(net_files, nms_threshold=0.5).detect(image)
    assert len(kept) == 2 and kept.confidence[0] > kept.confidence[1]


def test_boxes_clipped_to_the_image(net_files):
    result = detector(net_files).detect(paint({(0, 0): PERSON}))
    x, y, w, h = result.tlwh[0]
    assert x == 0.0 and y >= 0.0 and x + w <= IMAGE_W
    assert w == pytest.approx(expected_box(0, 0)[0] + expected_box(0, 0)[2])


def test_empty_image_gives_no_detections(net_files):
    result = detector(net_files).detect(np.zeros((IMAGE_H, IMAGE_W, 3), np.uint8))
    assert result.tlwh.shape == (0, 4) and len(result) == 0


def test_feature_layer_is_returned(net_files):
    result = detector(net_files, feature_layer="conv_0").detect(paint({(2, 3): PERSON}))
    assert result.feature_map.shape == (5 + CLASSES, GRID, GRID)
    with pytest.raises(ValueError, match="not a layer"):
        detector(net_files, feature_layer="no_such_layer")


def test_grey_image_rejected(net_files):
    with pytest.raises(ValueError, match="RGB"):
        detector(net_files).detect(np.zeros((IMAGE_H, IMAGE_W), np.uint8))


# -- file errors ----------------------------------------------------------------------------------------
def test_missing_files(net_files, tmp_path):
    cfg, weights = net_files
    with pytest.raises(FileNotFoundError, match="not found"):
        PersonDetector(DetectorConfig(model=str(tmp_path / "none.cfg"), weights=str(weights)))
    with pytest.raises(FileNotFoundError, match="not found"):
        PersonDetector(DetectorConfig(model=str(cfg), weights=str(tmp_path / "none.weights")))


def test_truncated_and_oversized_weights(net_files, tmp_path):
    cfg, weights = net_files
    data = weights.read_bytes()
    short, long = tmp_path / "short.weights", tmp_path / "long.weights"
    short.write_bytes(data[:-4])
    long.write_bytes(data + b"\0" * 4)
    with pytest.raises(ValueError, match="truncated"):
        PersonDetector(DetectorConfig(model=str(cfg), weights=str(short)))
    with pytest.raises(ValueError, match="too long"):
        PersonDetector(DetectorConfig(model=str(cfg), weights=str(long)))


def test_corrupt_cfg_and_unknown_format(net_files, tmp_path):
    _, weights = net_files
    bad = tmp_path / "bad.cfg"
    bad.write_text("this is not a cfg\n")
    with pytest.raises(ValueError, match="not a Darknet cfg"):
        PersonDetector(DetectorConfig(model=str(bad), weights=str(weights)))
    other = tmp_path / "model.pb"
    other.write_bytes(b"\0")
    with pytest.raises(ValueError, match="unknown model format"):
        PersonDetector(DetectorConfig(model=str(other)))


def test_invalid_config():
    with pytest.raises(ValueError, match="multiple of 32"):
        DetectorConfig(model="x.cfg", input_width=100)
    with pytest.raises(ValueError, match="thresholds"):
        DetectorConfig(model="x.cfg", confidence_threshold=1.5)


# -- Darknet files ----------------------------------------------------------------------------------------
def test_yolov3_cfg_matches_the_real_weights_size():
    """The published yolov3.weights has 248,007,048 bytes."""
    sections = darknet.parse_cfg(darknet.yolov3_cfg())
    assert sum(1 for s in sections if s.type == "convolutional") == 75
    assert darknet.expected_weights_bytes(sections) == 248_007_048


def test_header_versions():
    assert darknet.header_bytes(0, 1) == 16 and darknet.header_bytes(0, 2) == 20


def test_written_weights_have_the_checked_size(tmp_path):
    sections = darknet.parse_cfg(CFG)
    path = tmp_path / "w.weights"
    darknet.write_weights(sections, path)
    assert path.stat().st_size == darknet.expected_weights_bytes(sections)
    assert struct.unpack("<3iq", path.read_bytes()[:20]) == (0, 2, 0, 0)


def test_route_and_unsupported_layers():
    text = "[net]\nchannels=3\n[convolutional]\nfilters=4\nsize=1\n[route]\nlayers=-1,0\n" \
           "[convolutional]\nfilters=2\nsize=1\n"
    assert darknet.conv_parameter_counts(darknet.parse_cfg(text)) == [4 + 4 * 3, 2 + 2 * 8]
    with pytest.raises(ValueError, match="unsupported"):
        darknet.conv_parameter_counts(darknet.parse_cfg("[net]\n[connected]\noutput=10\n"))
