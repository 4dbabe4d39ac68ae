"""Fill a message from a YAML mapping like ``ros2 topic pub`` (Jazzy ``set_message_fields``).

The rules of ``rosidl_runtime_py/set_message.py`` (Jazzy), which
``rosidl_runtime_py`` does not let us import here:

* Every key must be a field (``getattr`` raises ``AttributeError`` otherwise).
* ``array.array`` fields are rebuilt with their typecode, ``numpy.ndarray``
  fields with their dtype; a value of exactly the field's type is taken as is;
  anything else goes through the field type's constructor (``float(5)``,
  ``str(5)``), and when that raises ``TypeError`` (a nested message given a
  mapping) a default instance is filled recursively.
* Sequences of messages: each element mapping fills a new element.
* ``'auto'`` for a ``std_msgs/Header`` field and ``'now'`` for a
  ``builtin_interfaces/Time`` field (with the ``expand_*`` flags, as ``pub``
  passes them) return setters that stamp the current time at each publish.
* One departure, for ``byte`` fields: an integer 0-255 is that byte
  (``level: 2`` is ``b'\\x02'``; Jazzy calls ``bytes(2)``, two zero bytes, which
  its own setter then refuses or, unchecked, publishes as ``\\0``), in a
  sequence or array of bytes too; YAML binary (``!!binary Ag==``) works as before;
  an integer outside 0-255 is a ``ValueError``.
* The rclpy setters validate ranges and types (``AssertionError``) when the
  message checks its fields (``check_fields=True`` or ``ROS_PYTHON_CHECK_FIELDS=1``;
  Jazzy's default is off). Nested messages built here inherit the parent's setting.
"""
from __future__ import annotations

import array
import copy
import importlib
from functools import partial
from typing import Any, Callable

import numpy
from rosidl_parser.definition import AbstractNestedType, BasicType, NamespacedType

HEADER_CLASS = "std_msgs.msg._header.Header"
TIME_CLASS = "builtin_interfaces.msg._time.Time"


def _slot_types(msg: Any) -> dict[str, Any]:
    return dict(zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES))


def new_like(cls: type, parent: Any) -> Any:
    """A default ``cls`` instance that checks its fields when ``parent`` does."""
    check = getattr(parent, "_check_fields", None)
    if check is None or not hasattr(cls, "get_fields_and_field_types"):
        return cls()
    return cls(check_fields=check)


def _is_byte(slot: Any) -> bool:
    return isinstance(slot, BasicType) and slot.typename == "octet"


def _byte(name: str, given: Any) -> Any:
    """An integer 0-255 as the one byte it names; anything else unchanged (bytes, or left to the setter)."""
    if isinstance(given, bool) or not isinstance(given, int):
        return given
    if not 0 <= given <= 255:
        raise ValueError(f"The '{name}' field is a byte: an integer in [0, 255] or !!binary, got {given}")
    return bytes([given])


def _element_class(value_type: NamespacedType) -> type:
    *module, name = value_type.namespaced_name()
    return getattr(importlib.import_module(".".join(module)), name)


def _fill(msg: Any, values: Any, stamp_setters: list[Callable[[Any], None]],
          expand_header_auto: bool, expand_time_now: bool) -> None:
    values = copy.deepcopy(values)
    try:
        items = values.items()
    except AttributeError:
        raise TypeError(f"Value '{values}' is expected to be a dictionary but is a "
                        f"{type(values).__name__}") from None
    for name, given in items:
        current = getattr(msg, name)
        slot = _slot_types(msg)[name]
        if _is_byte(slot):
            given = _byte(name, given)
        elif isinstance(slot, AbstractNestedType) and _is_byte(slot.value_type) and isinstance(given, list):
            given = [_byte(name, item) for item in given]
        field_type = type(current)
        qualified = f"{field_type.__module__}.{field_type.__name__}"
        if field_type is array.array:
            value = array.array(current.typecode, given)
        elif field_type is numpy.ndarray:
            value = numpy.array(given, dtype=current.dtype)
        elif type(given) is field_type:
            value = given
        elif qualified == HEADER_CLASS and given == "auto" and expand_header_auto:
            stamp_setters.append(partial(setattr, current, "stamp"))
            continue
        elif qualified == TIME_CLASS and given == "now" and expand_time_now:
            stamp_setters.append(partial(setattr, msg, name))
            continue
        else:
            try:
                value = field_type(given)
            except TypeError:
                value = new_like(field_type, msg)
                _fill(value, given, stamp_setters, expand_header_auto, expand_time_now)
        if isinstance(slot, AbstractNestedType) and isinstance(slot.value_type, NamespacedType):
            element_class = _element_class(slot.value_type)
            for i, item in enumerate(list(value)):
                element = new_like(element_class, msg)
                _fill(element, item, stamp_setters, expand_header_auto, expand_time_now)
                value[i] = element
        setattr(msg, name, value)


def set_message_fields(msg: Any, values: Any, *, expand_header_auto: bool = False,
                       expand_time_now: bool = False) -> list[Callable[[Any], None]]:
    """Set the fields of ``msg`` from the mapping ``values``.

    Returns
    -------
    list
        Setters taking a ``builtin_interfaces/Time`` (for ``'auto'``/``'now'`` values).

    Raises
    ------
    AttributeError
        For a key that is not a field.
    TypeError, ValueError, AssertionError
        For a value that does not fit its field.
    """
    setters: list[Callable[[Any], None]] = []
    _fill(msg, values, setters, expand_header_auto, expand_time_now)
    return setters
