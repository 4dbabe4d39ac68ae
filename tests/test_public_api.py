"""A user's imports: silc_ros.laws, silc_ros.loop and silc_ros.model export what the docs' examples use."""
from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


@pytest.mark.parametrize("package", ["silc_ros.laws", "silc_ros.loop", "silc_ros.model"])
def test_every_exported_name_is_there(package):
    module = importlib.import_module(package)
    assert module.__all__ and sorted(dir(module)) == sorted(module.__all__)
    for name in module.__all__:
        assert getattr(module, name) is getattr(importlib.import_module(f"{package}.{module._WHERE[name]}"), name)


def test_the_docs_import_what_exists_and_the_core_from_its_packages():
    lines = [(doc.name, m.group(1), m.group(2)) for doc in DOCS
             for m in re.finditer(r"^from (silc_ros[\w.]*) import ([\w, ]+?)(?:,\s*\\)?$", doc.read_text(), re.M)]
    assert lines
    for doc, module, names in lines:
        assert not re.fullmatch(r"silc_ros\.(laws|loop|model)\..+", module), f"{doc}: import {names} from " \
            f"{module.rsplit('.', 1)[0]}, not {module}"
        imported = importlib.import_module(module)
        for name in filter(None, (n.strip() for n in names.split(","))):
            assert hasattr(imported, name), f"{doc}: {module} has no {name}"
