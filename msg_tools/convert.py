"""Messages to YAML, CSV and ordered dicts with the rules of Jazzy's ``rosidl_runtime_py.convert``.

``ros2 topic echo`` prints ``message_to_yaml(msg)`` followed by ``---`` (or
``message_to_csv(msg)`` with ``--csv``). ``rosidl_runtime_py`` is not
installable here, so this module implements the same rules, checked against
its source (``rosidl_runtime_py/convert.py``, Jazzy, and
``ros2topic/verb/echo.py``):

* Fields in ``.msg`` order: ``get_fields_and_field_types()`` zipped with
  ``SLOT_TYPES`` (``message_to_ordereddict``).
* ``bytes`` values (the ``byte`` type) become a ``str`` of ``chr(b)`` per byte,
  so ``level: 2`` of ``diagnostic_msgs/DiagnosticStatus`` prints as
  ``level: "\\x02"`` (``_convert_value``, first branch).
* Strings longer than ``truncate_length`` are cut and get ``...`` appended;
  with ``no_str`` a string becomes ``<string length: <N>>``.
* Sequences (``list``, ``tuple``, ``array.array``, ``numpy.ndarray``) longer
  than ``truncate_length`` keep their first ``truncate_length`` elements and
  get one more element, the string ``'...'``; with ``no_arr`` a *field* that is
  a sequence becomes ``<sequence type: T, length: N>``,
  ``<sequence type: T[M], length: N>`` (bounded) or ``<array type: T[N]>``
  (fixed size). Elements of ``array.array`` become Python ``int``/``float``.
* ``numpy`` scalars become Python scalars (``.item()``); ``bool``, ``int``,
  ``float`` stay as they are; anything else is a nested message.
* YAML is ``yaml.dump(..., allow_unicode=True, width=sys.maxsize,
  default_flow_style=flow_style)`` with an ordered-mapping representer that
  builds a plain ``MappingNode`` (so mappings stay in block style even with
  ``flow_style``; only sequences become ``[a, b]``).

>>> from std_msgs.msg import String
>>> message_to_yaml(String(data="hello"))
'data: hello\\n'
"""
from __future__ import annotations

import array
import sys
from collections import OrderedDict
from typing import Any

import numpy
import yaml
from rosidl_parser.definition import (
    AbstractString,
    AbstractWString,
    Array,
    BasicType,
    BoundedSequence,
    NamedType,
    NamespacedType,
    UnboundedSequence,
)

SEQUENCE_TYPES = (list, tuple, array.array, numpy.ndarray)
TRUNCATION_MARK = "..."


class _EchoDumper(yaml.Dumper):
    """``yaml.Dumper`` with the ordered-mapping representer ros2cli registers globally."""


def _represent_ordered(dumper: yaml.Dumper, data: OrderedDict) -> yaml.MappingNode:
    # A MappingNode without flow_style: block style whatever default_flow_style says
    # (rosidl_runtime_py convert.py, __represent_ordereddict).
    pairs = [(dumper.represent_data(k), dumper.represent_data(v)) for k, v in data.items()]
    return yaml.MappingNode("tag:yaml.org,2002:map", pairs)


_EchoDumper.add_representer(OrderedDict, _represent_ordered)


def _element_type_name(value_type: Any) -> str:
    if isinstance(value_type, BasicType):
        return value_type.typename
    if isinstance(value_type, AbstractString):
        return "string"
    if isinstance(value_type, AbstractWString):
        return "wstring"
    if isinstance(value_type, NamedType):
        return value_type.name
    if isinstance(value_type, NamespacedType):
        return "/".join(value_type.namespaced_name())
    return "unknown"


def abbreviate_array(value: Any, field_type: Any) -> str:
    """The ``--no-arr`` placeholder of a sequence field (``__abbreviate_array_info``)."""
    element = _element_type_name(getattr(field_type, "value_type", None))
    if isinstance(field_type, Array):
        return f"<array type: {element}[{field_type.size}]>"
    if isinstance(field_type, BoundedSequence):
        return f"<sequence type: {element}[{field_type.maximum_size}], length: {len(value)}>"
    if isinstance(field_type, UnboundedSequence):
        return f"<sequence type: {element}, length: {len(value)}>"
    return "unknown"


def _fields(msg: Any) -> list[tuple[str, Any]]:
    return list(zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES))


def convert_value(value: Any, *, field_type: Any = None, truncate_length: int | None = None,
                  no_arr: bool = False, no_str: bool = False) -> Any:
    """Plain-Python form of one field value (``_convert_value`` of rosidl_runtime_py)."""
    options = dict(truncate_length=truncate_length, no_arr=no_arr, no_str=no_str)
    if isinstance(value, bytes):
        cut = value if truncate_length is None else value[:truncate_length]
        text = "".join(chr(b) for b in cut)
        return text + TRUNCATION_MARK if len(cut) < len(value) else text
    if isinstance(value, str):
        if no_str:
            return f"<string length: <{len(value)}>>"
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + TRUNCATION_MARK
        return value
    if isinstance(value, SEQUENCE_TYPES):
        if no_arr and field_type is not None:
            return abbreviate_array(value, field_type)
        container = tuple if isinstance(value, tuple) else list
        cut = truncate_length is not None and len(value) > truncate_length
        items = [convert_value(v, **options) for v in (value[:truncate_length] if cut else value)]
        return container(items + [TRUNCATION_MARK] if cut else items)
    if isinstance(value, numpy.number):
        return value.item()
    if isinstance(value, (bool, float, int)):
        return value
    return message_to_ordereddict(value, **options)


def message_to_ordereddict(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False,
                           no_str: bool = False) -> OrderedDict:
    """``OrderedDict`` of the message's fields in ``.msg`` order."""
    return OrderedDict(
        (name, convert_value(getattr(msg, name, None), field_type=slot,
                             truncate_length=truncate_length, no_arr=no_arr, no_str=no_str))
        for name, slot in _fields(msg))


def message_to_yaml(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False,
                    no_str: bool = False, flow_style: bool = False) -> str:
    """The YAML text ``ros2 topic echo`` prints for ``msg`` (without the ``---`` line)."""
    return yaml.dump(
        message_to_ordereddict(msg, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str),
        Dumper=_EchoDumper, allow_unicode=True, width=sys.maxsize, default_flow_style=flow_style)


def _csv_value(value: Any, field_type: Any, truncate_length: int | None, no_arr: bool,
               no_str: bool) -> str:
    if isinstance(value, SEQUENCE_TYPES):
        if no_arr and field_type is not None:
            return abbreviate_array(value, field_type)
        parts: list[str] = []
        for i, item in enumerate(value):
            if truncate_length is not None and i >= truncate_length:
                parts.append(TRUNCATION_MARK)
                break
            parts.append(_csv_value(item, None, truncate_length, no_arr, no_str))
        return ",".join(parts)
    if isinstance(value, (bool, bytes, float, int, str, numpy.number)):
        if no_str and isinstance(value, str):
            return f"<string length: <{len(value)}>>"
        if isinstance(value, (bytes, str)) and truncate_length is not None \
                and len(value) > truncate_length:
            mark = TRUNCATION_MARK.encode() if isinstance(value, bytes) else TRUNCATION_MARK
            value = value[:truncate_length] + mark
        return str(value)   # bytes print as b'\x02', as in message_to_csv
    return message_to_csv(value, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str)


def message_to_csv(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False,
                   no_str: bool = False) -> str:
    """The line ``ros2 topic echo --csv`` prints: every leaf value, comma separated."""
    return ",".join(_csv_value(getattr(msg, name), slot, truncate_length, no_arr, no_str)
                    for name, slot in _fields(msg))
