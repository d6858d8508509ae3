"""``obsgym list``: a table that fits 100 columns, a wide one, and CSV and JSON of every field."""

from __future__ import annotations

import csv
import io
import json

import pytest

import obsgym
from obsgym.registration import ENV_SPECS, EnvInfo
from train import cli


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    assert cli.main(["list", *argv]) == 0
    return capsys.readouterr().out


def _fields(spec: EnvInfo) -> dict[str, str]:
    return {
        "id": spec.id,
        "action": spec.kind,
        "scenario": spec.scenario,
        "plant": spec.plant,
        "sensing": spec.sensing,
        "noise": spec.noise,
        "reference": spec.reference,
    }


def test_the_default_table_fits_100_columns_and_lists_every_id(capsys) -> None:
    lines = _run(capsys).splitlines()
    assert max(len(line) for line in lines) <= 100, max(lines, key=len)
    assert lines[0].split() == ["id", "action", "scenario", "sensing"]
    assert len(lines) == 2 + len(obsgym.env_ids())
    for spec in ENV_SPECS:
        line = next(ln for ln in lines if ln.startswith(spec.id + " "))
        for text in (spec.kind, spec.scenario, spec.sensing):
            assert text in line, (spec.id, text)


def test_wide_adds_the_plant_noise_and_reference(capsys) -> None:
    lines = _run(capsys, "--wide").splitlines()
    assert lines[0].split() == list(_fields(ENV_SPECS[0]))
    for spec in ENV_SPECS:
        line = next(ln for ln in lines if ln.startswith(spec.id + " "))
        for text in _fields(spec).values():
            assert text in line, (spec.id, text)


def test_csv_parses_and_holds_every_field_of_every_id(capsys) -> None:
    records = list(csv.DictReader(io.StringIO(_run(capsys, "--format", "csv"))))
    assert [r["id"] for r in records] == list(obsgym.env_ids())
    for spec, record in zip(ENV_SPECS, records, strict=True):
        kwargs = json.loads(record.pop("kwargs"))
        assert record == _fields(spec)
        assert kwargs == dict(spec.kwargs)


def test_json_parses_and_holds_every_field_of_every_id(capsys) -> None:
    records = json.loads(_run(capsys, "--format", "json"))
    assert [r["id"] for r in records] == list(obsgym.env_ids())
    for spec, record in zip(ENV_SPECS, records, strict=True):
        assert record.pop("kwargs") == dict(spec.kwargs)
        assert record == _fields(spec)


def test_format_and_markdown_exclude_each_other(capsys) -> None:
    assert cli.main(["list", "--format", "csv", "--markdown"]) == 2
    assert "not allowed with argument" in capsys.readouterr().err
