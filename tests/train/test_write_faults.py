"""``obsgym report`` and ``obsgym evaluate --json`` on a full disk (ENOSPC) or past a file-size
limit (EFBIG): one line naming the file and the cause, exit 1, and no empty or partial file.

The failure is planted in the lowest write each file goes through (matplotlib's ``savefig``,
``Path.write_text``, the CSV writer's file): it writes part of the bytes, then raises the
``OSError`` the kernel would.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

import matplotlib.figure
import pytest

from train import cli

CAUSES = {errno.ENOSPC: "No space left on device (ENOSPC)", errno.EFBIG: "File too large (EFBIG)"}


def _fail(code: int) -> OSError:
    return OSError(code, os.strerror(code))


def _plant(monkeypatch: pytest.MonkeyPatch, target: str, code: int) -> None:
    """Writes of a file named ``target`` (or its temporary file) write 5 bytes, then fail."""
    real_savefig = matplotlib.figure.Figure.savefig
    real_write_text = Path.write_text
    real_open = open

    def hit(name: object) -> bool:
        return target in Path(str(name)).name

    def savefig(self, fname, *args, **kwargs):
        if hit(fname):
            Path(fname).write_bytes(b"\x89PNG\r")
            raise _fail(code)
        return real_savefig(self, fname, *args, **kwargs)

    def write_text(self, data, *args, **kwargs):
        if hit(self):
            real_write_text(self, data[:5], *args, **kwargs)
            raise _fail(code)
        return real_write_text(self, data, *args, **kwargs)

    class Partial:
        """A text file that takes 5 characters, then fails (as a full disk at a flush)."""

        def __init__(self, fh):
            self.fh = fh

        def write(self, text: str) -> int:
            self.fh.write(text[:5])
            self.fh.flush()
            raise _fail(code)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()

    def csv_open(file, mode="r", *args, **kwargs):
        fh = real_open(file, mode, *args, **kwargs)
        return Partial(fh) if "w" in mode and hit(file) else fh

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    monkeypatch.setattr(Path, "write_text", write_text)
    monkeypatch.setattr("train.evaluation.render.open", csv_open, raising=False)
    monkeypatch.setattr("train.evaluation.report.open", csv_open, raising=False)


def _one_line(capsys: pytest.CaptureFixture[str], command: str) -> str:
    err = capsys.readouterr().err.strip()
    lines = [x for x in err.splitlines() if "error" in x]
    assert "Traceback" not in err, err
    assert len(lines) == 1 and lines[0].startswith(f"obsgym {command}: error: "), err
    return lines[0]


def _no_partial_file(folder: Path) -> None:
    leftovers = [p.name for p in folder.rglob("*") if p.is_file() and p.suffix == ".tmp"]
    assert leftovers == []


CODES = pytest.mark.parametrize("code", sorted(CAUSES), ids=errno.errorcode.get)


@CODES
@pytest.mark.parametrize(
    "target",
    ["obsgym_LTIGain-v0_mse_db.png", "results.csv", "episodes.csv", "results.json", "report.md"],
)
def test_report_on_a_failed_write_is_one_line_and_leaves_no_partial_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
    target: str, code: int,
) -> None:  # fmt: skip
    out = tmp_path / "report"
    _plant(monkeypatch, target, code)
    argv = ["report", "--runs-dir", str(tmp_path / "none"), "--env", "LTIGain-v0"]
    assert cli.main([*argv, "--episodes", "2", "--no-progress", "--out", str(out)]) == 1
    line = _one_line(capsys, "report")
    assert f"cannot write {out / target}: {CAUSES[code]}" in line, line
    assert not (out / target).exists()
    _no_partial_file(out)


@CODES
def test_evaluate_json_on_a_failed_write_is_one_line_and_leaves_no_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], code: int
) -> None:
    path = tmp_path / "numbers.json"
    _plant(monkeypatch, "numbers.json", code)
    argv = ["evaluate", "--baseline", "kalman", "--env", "LTIGain-v0", "--episodes", "2"]
    assert cli.main([*argv, "--json", str(path)]) == 1
    line = _one_line(capsys, "evaluate")
    assert f"cannot write {path}: {CAUSES[code]}" in line, line
    assert list(tmp_path.iterdir()) == []
