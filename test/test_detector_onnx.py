"""The ONNX loader, on small ONNX models written here byte by byte (no onnx package needed).

The model pools the input image to its channel means and maps them linearly to a fixed set of
candidate rows, ``(cx, cy, w, h, [objectness,] class scores)`` in network-input pixels. Row 0's
objectness is 0.9 x the mean red level, so the network's output depends on the image.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest

from perception.detector import DetectorConfig, PersonDetector

SIZE = 64


# -- a minimal protobuf writer for onnx.proto (field numbers from the ONNX IR spec) ----------------
def varint(value: int) -> bytes:
    out = bytearray()
    value &= (1 << 64) - 1
    while True:
        byte = value & 0x7F
        value >>= 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def field_varint(number: int, value: int) -> bytes:
    return varint(number << 3) + varint(value)


def field_bytes(number: int, payload: bytes | str) -> bytes:
    payload = payload.encode() if isinstance(payload, str) else payload
    return varint(number << 3 | 2) + varint(len(payload)) + payload


def tensor(name: str, array: np.ndarray) -> bytes:
    data_type = {np.dtype(np.float32): 1, np.dtype(np.int64): 7}[array.dtype]
    dims = b"".join(field_varint(1, d) for d in array.shape)
    return dims + field_varint(2, data_type) + field_bytes(8, name) + field_bytes(9, array.tobytes())


def value_info(name: str, shape: tuple[int, ...]) -> bytes:
    dims = b"".join(field_bytes(1, field_varint(1, d)) for d in shape)
    tensor_type = field_varint(1, 1) + field_bytes(2, dims)
    return field_bytes(1, name) + field_bytes(2, field_bytes(1, tensor_type))


def node(op: str, inputs: list[str], outputs: list[str], **attributes: int | list[int]) -> bytes:
    out = b"".join(field_bytes(1, i) for i in inputs) + b"".join(field_bytes(2, o) for o in outputs)
    out += field_bytes(3, f"{op}_{outputs[0]}") + field_bytes(4, op)
    for name, value in attributes.items():
        if isinstance(value, list):
            attribute = field_bytes(1, name) + b"".join(field_varint(8, v) for v in value) + field_varint(20, 7)
        else:
            attribute = field_bytes(1, name) + field_varint(3, value) + field_varint(20, 2)
        out += field_bytes(5, attribute)
    return out


def write_model(path, weight: np.ndarray, bias: np.ndarray, rows: int, columns: int, transposed: bool) -> None:
    """images (1, 3, S, S) -> mean per channel -> x W + b -> (1, rows, columns) [-> (1, columns, rows)]."""
    nodes = [node("GlobalAveragePool", ["images"], ["pooled"]),
             node("Flatten", ["pooled"], ["flat"], axis=1),
             node("MatMul", ["flat", "W"], ["mm"]),
             node("Add", ["mm", "B"], ["sum"]),
             node("Reshape", ["sum", "shape"], ["rows" if transposed else "output"])]
    if transposed:
        nodes.append(node("Transpose", ["rows"], ["output"], perm=[0, 2, 1]))
    out_shape = (1, columns, rows) if transposed else (1, rows, columns)
    graph = b"".join(field_bytes(1, n) for n in nodes) + field_bytes(2, "test")
    graph += field_bytes(5, tensor("W", weight.astype(np.float32)))
    graph += field_bytes(5, tensor("B", bias.astype(np.float32).reshape(1, -1)))
    graph += field_bytes(5, tensor("shape", np.array([1, rows, columns], np.int64)))
    graph += field_bytes(11, value_info("images", (1, 3, SIZE, SIZE)))
    graph += field_bytes(12, value_info("output", out_shape))
    model = field_varint(1, 8) + field_bytes(2, "crowdnav-test") + field_bytes(7, graph)
    model += field_bytes(8, field_bytes(1, "") + field_varint(2, 13))
    path.write_bytes(model)


# Candidates in input pixels (64x64): a person, a non-person, a faint person, then empty rows
# (real models have thousands of candidates: the longer output axis is the candidates').
CANDIDATES = np.vstack([np.array([
    # cx,   cy,   w,    h,   obj, person, other
    [32.0, 24.0, 16.0, 32.0, 0.0, 0.9, 0.1],
    [10.0, 10.0, 8.0, 8.0, 0.9, 0.05, 0.9],
    [50.0, 50.0, 8.0, 16.0, 0.1, 0.9, 0.1],
]), np.zeros((17, 7))])


def model_file(tmp_path, objectness: bool, transposed: bool):
    rows = CANDIDATES if objectness else np.delete(CANDIDATES, 4, axis=1)
    if not objectness:
        rows = rows.copy()
        rows[0, 4] = 0.0  # YOLOv8: the class score alone; row 0's comes from the image
        rows[2, 4] = 0.1
    columns = rows.shape[1]
    weight = np.zeros((3, rows.size))
    # Row 0's score column (objectness, or the person score without it) = 0.9 x mean red.
    weight[0, 4] = 0.9
    path = tmp_path / f"model_{objectness}_{transposed}.onnx"
    write_model(path, weight, rows.reshape(-1), len(rows), columns, transposed)
    return path


@pytest.mark.parametrize("objectness, transposed", [(True, False), (False, True)])
def test_onnx_person_rows_scaled_to_the_image(tmp_path, objectness, transposed):
    path = model_file(tmp_path, objectness, transposed)
    det = PersonDetector(DetectorConfig(model=str(path), input_width=SIZE, input_height=SIZE,
                                        confidence_threshold=0.3, onnx_objectness=objectness))
    red = np.zeros((480, 640, 3), np.uint8)
    red[..., 0] = 255
    result = det.detect(red)
    assert len(result) == 1
    # (32, 24, 16, 32) at 64x64 -> x 10, y 7.5 in a 640x480 image.
    np.testing.assert_allclose(result.tlwh[0], [(32 - 8) * 10, (24 - 16) * 7.5, 16 * 10, 32 * 7.5], atol=1e-3)
    assert result.confidence[0] == pytest.approx(0.81 if objectness else 0.9, abs=1e-4)
    assert len(det.detect(np.zeros((480, 640, 3), np.uint8))) == 0  # no red: row 0 scores 0


def test_corrupt_onnx_file(tmp_path):
    path = tmp_path / "broken.onnx"
    path.write_bytes(b"\x08\x07garbage" + struct.pack("<f", 1.0))
    with pytest.raises(ValueError, match="OpenCV could not load"):
        PersonDetector(DetectorConfig(model=str(path)))
