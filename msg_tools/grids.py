"""Numeric array messages as grids: their 2-D heightmap, their dimension labels and ``key=value`` identities.

Generic (any ROS graph): a ``std_msgs/*MultiArray`` is shaped by its
``layout.dim`` and a ``sensor_msgs/Image`` by its height and width (see
:mod:`msg_tools.arrays`). A message is a *grid* when it has two axes of size
> 1 left after dropping leading axes of size 1 (``1 × M × N`` is an ``M × N``
grid, as is an ``H × W`` single-channel image).

Dimension labels of the form ``key=value;key=value`` (for example
``job=j1;layer=3``, which names the job and layer of a map) are parsed into
an identity; plain labels (``rows``, ``cols``) are names of axes. Both
``export`` and ``foxglove`` use this module.

A pair whose key is in :data:`TAG_KEYS` (``auth=<hex>``: a message authentication
tag, such as the per-run signature of a SILC cell's maps and scans) is transport,
not identity: it is kept in :attr:`ArrayMessage.tags` and never named in what the
tools show or write (file names, CSV columns, npz label arrays, titles).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .arrays import image_to_numpy, is_image, is_multiarray, multiarray_to_numpy

_PAIR = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_.-]*)\s*=\s*(.*?)\s*$")
TAG_KEYS = frozenset({"auth"})


def parse_labels(label: str) -> dict[str, str]:
    """``{"job": "j1", "layer": "3"}`` of ``"job=j1;layer=3"``; ``{}`` unless every part is ``key=value``.

    >>> parse_labels("job=j1;layer=3")
    {'job': 'j1', 'layer': '3'}
    >>> parse_labels("rows")
    {}
    """
    parts = [p for p in (label or "").split(";") if p.strip()]
    pairs = [_PAIR.match(p) for p in parts]
    if not parts or not all(pairs):
        return {}
    return {m.group(1): m.group(2) for m in pairs}


@dataclass(frozen=True)
class ArrayMessage:
    """A decoded numeric message: the array, its axis labels and identity.

    Attributes
    ----------
    array : ndarray
        MultiArray shaped by ``layout.dim``; Image ``(height, width[, channels])``.
    dim_labels : tuple of str
        ``layout.dim[i].label`` (MultiArray) or ``("height", "width"[, "channel"])`` (Image).
    identity : dict
        The ``key=value`` pairs of every dimension label, merged in order, without the
        authentication tags.
    tags : dict
        The pairs whose key is in :data:`TAG_KEYS` (``{"auth": "<hex>"}``), as recorded.
    color : bool
        True for a multi-channel image (drawn as colours, not as a heightmap).
    """

    array: np.ndarray
    dim_labels: tuple[str, ...] = ()
    identity: dict[str, str] = field(default_factory=dict)
    color: bool = False
    tags: dict[str, str] = field(default_factory=dict)

    @property
    def heightmap(self) -> np.ndarray | None:
        """The ``M × N`` grid of the message, or None if it is not one (see module docstring)."""
        return None if self.color else as_grid(self.array)


def as_grid(array: np.ndarray) -> np.ndarray | None:
    """``array`` without its leading unit axes if that leaves exactly 2 axes (a grid), else None."""
    shape = list(array.shape)
    while len(shape) > 2 and shape[0] == 1:
        shape.pop(0)
    if len(shape) != 2:
        return None
    return array.reshape(shape)


def decode_array_message(msg: Any) -> ArrayMessage:
    """:class:`ArrayMessage` of a MultiArray or Image message; ``TypeError`` for anything else."""
    if is_multiarray(msg):
        labels = tuple(str(d.label) for d in msg.layout.dim)
        pairs: dict[str, str] = {}
        for label in labels:
            pairs.update(parse_labels(label))
        identity = {k: v for k, v in pairs.items() if k not in TAG_KEYS}
        tags = {k: v for k, v in pairs.items() if k in TAG_KEYS}
        return ArrayMessage(multiarray_to_numpy(msg), labels, identity, tags=tags)
    if is_image(msg):
        array = image_to_numpy(msg)
        labels = ("height", "width") if array.ndim == 2 else ("height", "width", "channel")
        return ArrayMessage(array, labels, {}, color=array.ndim == 3)
    raise TypeError(f"{type(msg).__name__} is not a numeric MultiArray or sensor_msgs/Image")


def safe_name(text: str) -> str:
    """``text`` with every character outside ``[A-Za-z0-9._-]`` replaced by ``_`` (file and topic names)."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", text.strip("/")) or "_"
