"""NumPy views of ``std_msgs/*MultiArray`` and ``sensor_msgs/Image`` messages (no per-element loops).

Layouts are row-major as the MultiArray documentation prescribes:
``dim[i].size`` is the length of axis ``i`` and ``dim[i].stride`` the product
``size[i] * size[i+1] * ... * size[-1]``; ``data_offset`` elements are skipped.
"""
from __future__ import annotations

import array as pyarray
from typing import Any, Sequence

import numpy as np

# MultiArray message name -> element dtype.
MULTIARRAY_DTYPES = {
    "Float32MultiArray": np.float32, "Float64MultiArray": np.float64,
    "Int8MultiArray": np.int8, "Int16MultiArray": np.int16, "Int32MultiArray": np.int32,
    "Int64MultiArray": np.int64, "UInt8MultiArray": np.uint8, "UInt16MultiArray": np.uint16,
    "UInt32MultiArray": np.uint32, "UInt64MultiArray": np.uint64, "ByteMultiArray": np.uint8,
}
# sensor_msgs/Image encodings with a single numeric channel (plus common multi-channel ones).
IMAGE_ENCODINGS = {
    "32FC1": (np.float32, 1), "64FC1": (np.float64, 1), "mono8": (np.uint8, 1),
    "8UC1": (np.uint8, 1), "mono16": (np.uint16, 1), "16UC1": (np.uint16, 1),
    "16SC1": (np.int16, 1), "32SC1": (np.int32, 1), "rgb8": (np.uint8, 3), "bgr8": (np.uint8, 3),
    "rgba8": (np.uint8, 4), "bgra8": (np.uint8, 4), "32FC3": (np.float32, 3),
}


def is_multiarray(msg: Any) -> bool:
    """True for ``std_msgs/*MultiArray`` instances."""
    return type(msg).__name__ in MULTIARRAY_DTYPES and hasattr(msg, "layout")


def is_image(msg: Any) -> bool:
    """True for ``sensor_msgs/Image`` instances."""
    return type(msg).__name__ == "Image" and hasattr(msg, "encoding") and hasattr(msg, "step")


def _flat(field: Any, dtype: Any) -> np.ndarray:
    if isinstance(field, (bytes, bytearray, memoryview)):
        return np.frombuffer(field, dtype=dtype)
    return np.asarray(field, dtype=dtype)


def multiarray_to_numpy(msg: Any) -> np.ndarray:
    """Array of a MultiArray message shaped by ``layout.dim`` (a 1-D array when dim is empty).

    Raises
    ------
    ValueError
        If ``data`` is too short for ``data_offset`` plus the dimensions.
    """
    dtype = MULTIARRAY_DTYPES.get(type(msg).__name__, np.float32)
    flat = _flat(msg.data, dtype)
    offset = int(msg.layout.data_offset)
    sizes = [int(d.size) for d in msg.layout.dim]
    if not sizes:
        return flat[offset:]
    count = int(np.prod(sizes))
    if flat.size < offset + count:
        raise ValueError(f"MultiArray data has {flat.size} elements, layout needs "
                         f"{offset} + {count}")
    return flat[offset:offset + count].reshape(sizes)


def _fill_layout(msg: Any, shape: Sequence[int], labels: Sequence[str] | None) -> None:
    from std_msgs.msg import MultiArrayDimension

    names = list(labels) if labels is not None else [f"dim{i}" for i in range(len(shape))]
    if len(names) != len(shape):
        raise ValueError(f"{len(names)} labels for an array of {len(shape)} dimensions")
    strides = np.cumprod([1, *reversed(list(shape))])[::-1][:-1] if shape else []
    msg.layout.dim = [MultiArrayDimension(label=str(n), size=int(s), stride=int(st))
                      for n, s, st in zip(names, shape, strides)]
    msg.layout.data_offset = 0


def _numpy_to_multiarray(array: Any, msg_class: type, dtype: Any, typecode: str,
                         labels: Sequence[str] | None) -> Any:
    arr = np.ascontiguousarray(array, dtype=dtype)
    msg = msg_class()
    _fill_layout(msg, arr.shape, labels)
    # array.array is taken by rclpy's setter without a per-element check (about 20x
    # faster than assigning the ndarray itself); filled straight from the array's buffer (one copy).
    data = pyarray.array(typecode)
    data.frombytes(memoryview(arr.reshape(-1)).cast("B"))
    msg.data = data
    return msg


def numpy_to_float32_multiarray(array: Any, labels: Sequence[str] | None = None) -> Any:
    """``std_msgs/Float32MultiArray`` holding ``array`` row-major, one dim per axis.

    ``stride[i] = prod(shape[i:])``; labels default to ``dim0, dim1, ...``.
    """
    from std_msgs.msg import Float32MultiArray
    return _numpy_to_multiarray(array, Float32MultiArray, np.float32, "f", labels)


def numpy_to_float64_multiarray(array: Any, labels: Sequence[str] | None = None) -> Any:
    """``std_msgs/Float64MultiArray`` holding ``array`` row-major (as :func:`numpy_to_float32_multiarray`)."""
    from std_msgs.msg import Float64MultiArray
    return _numpy_to_multiarray(array, Float64MultiArray, np.float64, "d", labels)


def image_to_numpy(msg: Any) -> np.ndarray:
    """Array ``(height, width)`` or ``(height, width, channels)`` of a ``sensor_msgs/Image``."""
    if msg.encoding not in IMAGE_ENCODINGS:
        raise ValueError(f"unsupported image encoding {msg.encoding!r}")
    dtype, channels = IMAGE_ENCODINGS[msg.encoding]
    dt = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    raw = _flat(msg.data, np.uint8)
    rows = raw[: msg.height * msg.step].reshape(msg.height, msg.step)
    row_bytes = msg.width * channels * dt.itemsize
    pixels = np.ascontiguousarray(rows[:, :row_bytes]).view(dt)
    shape = (msg.height, msg.width) if channels == 1 else (msg.height, msg.width, channels)
    return pixels.reshape(shape).astype(dt.newbyteorder("="), copy=False)


def numpy_to_image(array: Any, encoding: str = "32FC1", frame_id: str = "") -> Any:
    """``sensor_msgs/Image`` from a 2-D (or H×W×C) array in ``encoding``."""
    from sensor_msgs.msg import Image

    dtype, channels = IMAGE_ENCODINGS[encoding]
    arr = np.ascontiguousarray(array, dtype=dtype)
    msg = Image()
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(arr.shape[0]), int(arr.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = int(arr.shape[1] * channels * arr.itemsize)
    msg.data = arr.tobytes()
    return msg
