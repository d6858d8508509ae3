"""Text from run folders made safe for Markdown: one line, no markup of its own.

A run folder's name, the algorithm and keyword arguments of its ``config.yml``, and
the reasons a run was skipped all come from files the report does not control. Put
as they are into ``report.md``, a newline in a folder name starts new lines (rows,
headings, images) and a ``|`` splits a table cell. :func:`md` writes control
characters as visible escapes (``\\n``) and backslash-escapes the characters that
would make markup (CommonMark allows a backslash before any ASCII punctuation).
"""

from __future__ import annotations

__all__ = ["md"]

#: Characters that start or end Markdown markup inside a line (tables, links, HTML, code).
_MARKUP = frozenset("\\`*|<>[]!#&{}~")


def md(text: object) -> str:
    """``text`` as one line of literal Markdown.

    Examples
    --------
    >>> md("ppo_0\\n## injected | x")
    'ppo_0\\\\n\\\\#\\\\# injected \\\\| x'
    >>> md("gru (gru_0_20261223-164214)")
    'gru (gru_0_20261223-164214)'
    """
    out = []
    for ch in str(text):
        if ch == "\n":
            out.append("\\n")
        elif ch == "\r":
            out.append("\\r")
        elif ch == "\t":
            out.append("\\t")
        elif ord(ch) < 32 or ord(ch) == 127 or ch in "\u2028\u2029\x85":
            out.append(f"\\x{ord(ch):02x}")
        elif ch in _MARKUP:
            out.append("\\" + ch)
        else:
            out.append(ch)
    return "".join(out)
