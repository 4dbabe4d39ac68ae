"""Resolve ROS 2 message types and build their rosbag2 ``ros2msg`` schema text.

Message classes are imported by name (``pkg/msg/Type`` or ``pkg/Type``), and
their ``.msg`` definitions are read from the ament share directory of the
package. :func:`full_message_definition` concatenates the definition of a type
with those of all nested types exactly like rosbag2's
``LocalMessageDefinitionSource``: the main text first, then for each
dependency (sorted per message, recursively, each type once) a newline, a line
of 80 ``=``, a line ``MSG: pkg/Type`` and the dependency's text.
"""
from __future__ import annotations

import functools
import importlib
import json
import re
import sys
from pathlib import Path
from typing import Any

SEPARATOR = "=" * 80
PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})
# First token of every non-comment line of a .msg file (same rule as rosbag2).
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_NAME = re.compile(rf"^({_NAME})/(?:({_NAME})/)?({_NAME})$")


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """Split ``pkg/msg/Type`` or ``pkg/Type`` into ``(pkg, 'msg', Type)``.

    Raises
    ------
    ValueError
        If the name is not of either form.
    """
    match = _TYPE_NAME.match(type_name.strip())
    if not match:
        raise ValueError(f"not a ROS message type name: {type_name!r} (expected pkg/msg/Type)")
    package, namespace, name = match.groups()
    return package, namespace or "msg", name


def normalize_type_name(type_name: str) -> str:
    """Return the canonical ``pkg/msg/Type`` form of ``type_name``."""
    return "/".join(split_type_name(type_name))


def get_message_class(type_name: str) -> type:
    """Import and return the Python class of ``type_name`` (e.g. ``std_msgs/msg/String``).

    Raises
    ------
    ValueError
        If the module or class cannot be imported.
    """
    package, namespace, name = split_type_name(type_name)
    try:
        module = importlib.import_module(f"{package}.{namespace}")
        return getattr(module, name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"cannot import message type {type_name!r}: {exc}") from None


def message_type_name(msg_or_class: Any) -> str:
    """The ``pkg/msg/Type`` name of a message instance or class."""
    cls = msg_or_class if isinstance(msg_or_class, type) else type(msg_or_class)
    package = cls.__module__.split(".")[0]
    return f"{package}/msg/{cls.__name__}"


@functools.lru_cache(maxsize=None)
def package_share_directory(package: str) -> Path:
    """Share directory of an ament package.

    Uses ``ament_index_python`` when ``AMENT_PREFIX_PATH`` is set, else falls
    back to ``<sys.prefix>/share/<package>`` and to share directories above the
    package's Python module (pip-installed ROS wheels put ``.msg`` files there).
    """
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(package))
    except Exception:  # noqa: BLE001 - not found or no AMENT_PREFIX_PATH: try the fallbacks
        pass
    candidates = [Path(sys.prefix) / "share" / package]
    try:
        module = importlib.import_module(package)
        for parent in Path(module.__file__ or "").resolve().parents:
            candidates.append(parent / "share" / package)
    except ImportError:
        pass
    for candidate in candidates:
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"no share directory for ROS package {package!r}")


def definition_path(type_name: str, extension: str = ".msg") -> Path:
    """Path of the installed interface file (``.msg`` or ``.json``) of ``type_name``."""
    package, namespace, name = split_type_name(type_name)
    path = package_share_directory(package) / namespace / f"{name}{extension}"
    if not path.is_file():
        raise FileNotFoundError(f"no {extension} file for {type_name!r} at {path}")
    return path


@functools.lru_cache(maxsize=None)
def message_definition_text(type_name: str) -> str:
    """Verbatim text of the ``.msg`` file of ``type_name``."""
    return definition_path(type_name).read_text(encoding="utf-8")


def definition_dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types used in ``text``, as ``pkg/Type``, sorted."""
    found = set()
    for field_type in _FIELD_TYPE.findall(text):
        if field_type in PRIMITIVE_TYPES:
            continue
        found.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return sorted(found)


@functools.lru_cache(maxsize=None)
def full_message_definition(type_name: str) -> str:
    """Complete ``ros2msg`` schema of ``type_name`` as rosbag2 stores it in MCAP."""
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"message definition of {type_name!r} nests too deeply")
        text = message_definition_text(name)
        out = [text]
        for dep in definition_dependencies(text, split_type_name(name)[0]):
            key = normalize_type_name(dep)
            if key in seen:
                continue
            seen.add(key)
            out.append(f"\n{SEPARATOR}\nMSG: {dep}\n")
            out.append(append(dep, depth - 1))
        return "".join(out)

    return append(normalize_type_name(type_name), 50)


@functools.lru_cache(maxsize=None)
def type_description_hash(type_name: str) -> str:
    """RIHS01 type hash of ``type_name`` from its installed ``.json``, or ``''`` if unknown."""
    canonical = normalize_type_name(type_name)
    try:
        data = json.loads(definition_path(canonical, ".json").read_text(encoding="utf-8"))
    except (FileNotFoundError, ValueError):
        return ""
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == canonical:
            return str(entry.get("hash_string", ""))
    return ""
