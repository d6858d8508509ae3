"""The one renderer: a hostile name or command line never leaves its cell or its fence.

The oracle is the site's own Markdown (python-markdown with the ``tables`` and
``pymdownx.superfences`` extensions of ``mkdocs.yml``): the rendered HTML must hold no tag
the text brought (``<img``, ``<script``), and each hostile text must stay in one table cell
or one code block.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import markdown
import pytest

from train.evaluation.engine import Scores
from train.evaluation.leaderboard import Entry, Leaderboard, Provenance, write_leaderboard
from train.evaluation.render import fenced, fmt, fmt_time, md

EVIL = "x\n```\n<img src=x onerror=alert(1)>\n| a | b |\n## heading\n`` ` ```` <script>"


def _html(text: str) -> str:
    return markdown.markdown(text, extensions=["tables", "pymdownx.superfences"])


def test_md_keeps_a_hostile_text_in_one_table_cell() -> None:
    table = "| name | v |\n|---|---|\n| " + md(EVIL) + " | 1 |\n"
    html = _html(table)
    assert "<img" not in html and "<script" not in html and "<h2" not in html
    assert html.count("<tr>") == 2 and html.count("<td>") == 2  # one row, two cells
    assert "&lt;img src=x onerror=alert(1)&gt;" in html  # shown, as text


def test_fenced_keeps_a_hostile_command_in_its_code_block() -> None:
    lines = fenced(EVIL, "console")
    assert len(lines) == 3 and lines[0] == lines[2] + "console" and "\n" not in lines[1]
    html = _html("\n".join(["before", "", *lines, "", "after"]))
    assert "<img" not in html and "<script" not in html and "<h2" not in html
    assert html.count("<pre") == 1 and "after" in html.split("</pre>")[1]
    longest = max(len(m) for m in re.findall(r"`+", lines[1]))
    assert len(lines[2]) == longest + 1


def test_the_leaderboard_page_keeps_a_crafted_command_and_names_in_place(tmp_path: Path) -> None:
    """A --runs-dir with a newline, backticks and an <img> tag, a run named likewise."""
    prov = Provenance("abc", "2026-01-01 00:00 UTC", EVIL, EVIL, 2, "3.11",
                      f"obsgym leaderboard --runs-dir '{EVIL}'")  # fmt: skip
    env_id = "obsgym/LTIEstimate-v0"
    rows = (Entry(env_id, "kalman", "baseline", "mean over episodes", 0.1, 0.0, 0.2),
            Entry(env_id, EVIL, "learned", "IQM over seeds", 0.5, math.nan, math.nan,
                  train_time_s=math.nan))  # fmt: skip
    board = Leaderboard((env_id,), rows, 3, 10_000, prov, skipped=((EVIL, EVIL),))
    page = write_leaderboard(board, tmp_path).read_text(encoding="utf-8")
    html = _html(page)
    assert not re.search(r"<img[^>]*onerror|<script", html)  # the chart's own <img> only
    assert [h for h in re.findall(r"<h2[^>]*>(.*?)</h2>", html)] == [env_id, "Runs left out"]
    assert html.count("<pre") == 1 and "onerror" in html.split("</pre>")[0]


def test_one_number_formatter() -> None:
    assert [fmt(v) for v in (None, math.nan, math.inf, -math.inf, 0.12345)] == [
        "", "n/a", "inf", "-inf", "+0.123"]  # fmt: skip
    assert fmt(2.0, ".2f") == "2.00"
    assert [fmt_time(v) for v in (0.0123, 12.34, 1234.0, math.nan)] == [
        "12.3 ms", "12.3 s", "20.6 min", "n/a"]  # fmt: skip


def test_a_missing_row_names_the_rows() -> None:
    with pytest.raises(KeyError, match="no row 'x'; the rows are "):
        Scores("obsgym/LTIEstimate-v0", 2, 0, False, (), None).row("x")
