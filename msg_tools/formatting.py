"""Render rclpy messages as YAML-like text in the style of ``ros2 topic echo``.

Fields are walked generically through ``get_fields_and_field_types()``. Numeric
sequences longer than :data:`SUMMARY_THRESHOLD` elements are summarised as
``<array shape=(...) dtype=... min=.. max=.. mean=..>`` (shaped by the
MultiArray layout or the image size when there is one) unless ``full``.
"""
from __future__ import annotations

import array
from typing import Any

import numpy as np
import yaml

from .arrays import is_image, is_multiarray, message_to_numpy

SUMMARY_THRESHOLD = 16


def is_message(value: Any) -> bool:
    """True for rclpy message instances."""
    return hasattr(type(value), "get_fields_and_field_types")


def _scalar(value: Any) -> str:
    if isinstance(value, str):
        return _string(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (bytes, bytearray)):
        return repr(bytes(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value)


def _string(value: str) -> str:
    """Plain YAML scalar when unambiguous, else single-quoted (as ros2 topic echo prints)."""
    if value and value.strip() == value and "\n" not in value and value[0] not in "'\"[]{}#&*!|>%@`-?:,":
        try:
            if isinstance(yaml.safe_load(value), str) and ": " not in value and " #" not in value:
                return value
        except yaml.YAMLError:
            pass
    return "'" + value.replace("'", "''") + "'"


def _numeric(value: Any) -> np.ndarray | None:
    if isinstance(value, np.ndarray):
        return value
    if isinstance(value, array.array):
        return np.frombuffer(value, dtype=value.typecode) if value.typecode != "u" else None
    if isinstance(value, (bytes, bytearray, memoryview)):
        return np.frombuffer(value, dtype=np.uint8)
    return None


def summarize_array(arr: np.ndarray) -> str:
    """``<array shape=(..) dtype=.. min=.. max=.. mean=..>`` of a numeric array."""
    if arr.size == 0:
        return f"<array shape={tuple(arr.shape)} dtype={arr.dtype}>"
    values = arr.astype(np.float64, copy=False)
    return (f"<array shape={tuple(arr.shape)} dtype={arr.dtype} min={np.nanmin(values):.6g} "
            f"max={np.nanmax(values):.6g} mean={np.nanmean(values):.6g}>")


def _sequence_lines(name: str, value: Any, indent: str, full: bool, shaped: np.ndarray | None
                    ) -> list[str]:
    numeric = _numeric(value)
    length = len(value)
    if numeric is not None:
        if length > SUMMARY_THRESHOLD and not full:
            return [f"{indent}{name}: {summarize_array(shaped if shaped is not None else numeric)}"]
        return [f"{indent}{name}: {np.asarray(numeric).tolist()!s}"] if length <= SUMMARY_THRESHOLD \
            else [f"{indent}{name}:"] + [f"{indent}- {_scalar(v)}" for v in numeric.tolist()]
    if length == 0:
        return [f"{indent}{name}: []"]
    items = list(value)
    if not any(is_message(v) for v in items):
        if length > SUMMARY_THRESHOLD and not full and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in items):
            return [f"{indent}{name}: {summarize_array(np.asarray(items))}"]
        return [f"{indent}{name}:"] + [f"{indent}- {_scalar(v)}" for v in items]
    lines = [f"{indent}{name}:"]
    for item in items:
        sub = message_lines(item, indent + "  ", full)
        if sub:
            sub[0] = f"{indent}- " + sub[0][len(indent) + 2:]
        lines.extend(sub)
    return lines


def message_lines(msg: Any, indent: str = "", full: bool = False) -> list[str]:
    """Lines of the YAML-like rendering of ``msg`` (nested messages indented by two spaces)."""
    shaped = None
    if not full and (is_multiarray(msg) or is_image(msg)):
        try:
            shaped = message_to_numpy(msg)
        except (ValueError, TypeError):
            shaped = None
    lines: list[str] = []
    for name in msg.get_fields_and_field_types():
        value = getattr(msg, name)
        if is_message(value):
            sub = message_lines(value, indent + "  ", full)
            lines.append(f"{indent}{name}:" if sub else f"{indent}{name}: {{}}")
            lines.extend(sub)
        elif isinstance(value, (list, tuple, array.array, np.ndarray)) or (
                isinstance(value, (bytes, bytearray)) and name == "data"):
            lines.extend(_sequence_lines(name, value, indent, full,
                                         shaped if name == "data" else None))
        else:
            lines.append(f"{indent}{name}: {_scalar(value)}")
    return lines


def format_message(msg: Any, full: bool = False) -> str:
    """The whole rendering of ``msg`` followed by the ``---`` separator."""
    return "\n".join(message_lines(msg, "", full) + ["---"])
