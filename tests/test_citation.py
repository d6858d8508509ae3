"""The licence and the citation record: MIT as pyproject says, a valid CITATION.cff.

``CITATION.cff`` is validated against the Citation File Format 1.2.0 JSON schema, the
schema file of the format's own release (``tests/data``, ``$id``
``https://citation-file-format.github.io/1.2.0/schema.json``, as ``cffconvert
--validate`` ships it), with the format checks of ``jsonschema``. The version it names
is pyproject's, and the README and the docs' "Cite obsgym" sections name the same.
"""

from __future__ import annotations

import copy
import datetime
import json
import re
from pathlib import Path
from typing import Any

import jsonschema
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = Path(__file__).parent / "data" / "citation-file-format-1.2.0.schema.json"
PYPROJECT = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
VERSION = re.search(r'(?m)^version = "([^"]+)"$', PYPROJECT).group(1)  # type: ignore[union-attr]


def _cff() -> dict[str, Any]:
    # CFF is YAML 1.2; the record quotes nothing YAML 1.1 would read otherwise.
    return yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))


def _validator() -> jsonschema.Draft7Validator:
    schema = json.loads(SCHEMA.read_text(encoding="utf-8"))
    assert schema["$id"] == "https://citation-file-format.github.io/1.2.0/schema.json"
    jsonschema.Draft7Validator.check_schema(schema)
    return jsonschema.Draft7Validator(schema, format_checker=jsonschema.FormatChecker())


def _errors(record: dict[str, Any]) -> list[str]:
    return [e.message for e in _validator().iter_errors(record)]


def test_the_licence_is_mit_as_pyproject_says() -> None:
    text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("MIT License\n")
    assert "Copyright (c) 2026 the obsgym authors" in text
    assert 'THE SOFTWARE IS PROVIDED "AS IS", WITHOUT WARRANTY OF ANY KIND' in text
    assert re.search(r'(?m)^license = \{ text = "MIT" \}$', PYPROJECT)
    assert _cff()["license"] == "MIT"


def test_citation_cff_is_valid_cff_1_2_0() -> None:
    record = _cff()
    assert record["cff-version"] == "1.2.0"
    assert _errors(record) == []


def test_the_schema_check_rejects_what_cff_forbids() -> None:
    """The check can fail: a record without authors, a bad date or a bad licence fails it."""
    record = _cff()
    for key, value in (
        ("authors", None),
        ("date-released", "25 December 2026"),
        ("license", "MIT-ish"),
        ("cff-version", "1.1.0"),
    ):
        bad = copy.deepcopy(record)
        if value is None:
            del bad[key]
        else:
            bad[key] = value
        assert _errors(bad), f"a record with {key}={value!r} must not validate"
    assert _errors({**record, "date-released": datetime.date(2026, 12, 25).isoformat()}) == []


def test_the_record_names_the_version_of_pyproject() -> None:
    assert str(_cff()["version"]) == VERSION
    assert "obsgym" in _cff()["title"]


@pytest.mark.parametrize("page", ["README.md", "docs/index.md"])
def test_the_cite_sections_name_the_version(page: str) -> None:
    text = (ROOT / page).read_text(encoding="utf-8")
    section = text.split("## Cite obsgym", 1)[1].split("\n## ", 1)[0]
    assert f"version {VERSION}" in " ".join(section.split())
    bibtex = re.search(r"```bibtex\n(.*?)```", section, re.S)
    assert bibtex is not None, f"{page}: the Cite obsgym section gives a BibTeX entry"
    assert f"version = {{{VERSION}}}" in bibtex.group(1)
    assert "CITATION.cff" in section
