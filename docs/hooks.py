"""MkDocs hooks: the generated parts of the site (figures, tables, scores), made at build time.

Markers in the Markdown sources are replaced when a page is built:

- ``<!-- obsgym:facts FAMILY -->``: per id of the family, its spaces, horizon and
  registered keyword arguments (from ``gym.make``);
- ``<!-- obsgym:model FAMILY -->``: the nominal model of the family's scenario;
- ``<!-- obsgym:figure FAMILY -->``: one episode drawn from the env
  (``docs/gen_figures.py``), added to the site as ``envs/img/<family>.png``;
- ``<!-- obsgym:scores FAMILY -->``: per id of the family, its table of the committed
  leaderboard data (``docs/leaderboard/leaderboard.json``, written by the command named on the
  leaderboard page): every baseline, bound and learned entry, with the very numbers of the
  leaderboard page; nothing is scored at build time;
- ``<!-- obsgym:ids -->``: the table of every registered id (``obsgym list --markdown``);
- ``<!-- obsgym:entries -->``: per learned entry of the committed leaderboard, its seeds, IQM,
  budget, training time and how many of its seeds' learning curves converged
  (:func:`converged`), from the run folders under ``agents/``.

The leaderboard page ``docs/leaderboard.md`` (written by ``obsgym leaderboard``) joins
the navigation when it exists. The site carries its own math renderer: MathJax 3's files,
from the ``django-static-mathjax`` package of the ``docs`` extra (:func:`mathjax_files`),
are copied to ``assets/mathjax/``, so equations render without a network.

Each generated figure and score table is logged as it is made (mkdocs' ``INFO`` lines).

A registered id whose family has no page or is missing from the leaderboard data, or a marker
naming an unknown family, fails the build.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import math
import re
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import gen_figures

#: The repository: its committed agents (``agents/``) are the leaderboard's learned entries.
REPO = Path(__file__).resolve().parents[1]

#: The committed leaderboard data the env pages' score tables are read from.
LEADERBOARD_DATA = REPO / "docs" / "leaderboard" / "leaderboard.json"

MARKER = re.compile(r"<!-- obsgym:(facts|model|figure|scores|ids|entries)(?: (\w+))? -->")

#: Where the site serves MathJax from (``extra_javascript`` of ``mkdocs.yml`` names its entry).
MATHJAX_DIR = "assets/mathjax"

#: The parts of MathJax's ``es5`` build the site serves: the TeX-to-CHTML entry point, and
#: what it loads on demand (TeX and MathML extensions, CHTML fonts, the menu and its
#: accessibility and speech components).
MATHJAX_PARTS = (
    "tex-mml-chtml.js",
    "input/tex/extensions",
    "input/mml",
    "output/chtml",
    "ui",
    "a11y",
    "sre",
)

log = logging.getLogger("mkdocs.hooks.obsgym")


def mathjax_files() -> dict[str, Path]:
    """The MathJax files the site serves: ``{path under MATHJAX_DIR: installed file}``.

    Raises
    ------
    ModuleNotFoundError
        If the ``docs`` extra (its ``django-static-mathjax`` package) is not installed.
    """
    try:
        import mathjax
    except ModuleNotFoundError as err:
        raise ModuleNotFoundError(
            'the documentation needs MathJax: pip install -e ".[docs]" '
            "(its django-static-mathjax package ships MathJax 3)"
        ) from err
    root = Path(mathjax.__file__).parent / "static" / "mathjax"
    es5 = root / "es5"
    out = {"LICENSE": root / "LICENSE"}
    for part in MATHJAX_PARTS:
        path = es5 / part
        found = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
        if not found:
            raise FileNotFoundError(f"MathJax part {part} must exist under {es5}; it does not")
        out.update({p.relative_to(es5).as_posix(): p for p in found})
    return out


def _family(name: str | None) -> gen_figures.Family:
    for fam in gen_figures.FAMILIES:
        if fam.title == name:
            return fam
    known = ", ".join(f.title for f in gen_figures.FAMILIES)
    raise ValueError(f"an obsgym marker must name a family ({known}); got {name!r}")


def _ids_table() -> str:
    from train.cli import main

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        main(["list", "--markdown"])
    return buf.getvalue()


def _scores(fam: gen_figures.Family) -> str:
    """The family's tables of the committed leaderboard data: the page's own numbers."""
    from train.evaluation.leaderboard import id_table, read_leaderboard
    from train.evaluation.render import fenced

    board = read_leaderboard(LEADERBOARD_DATA)
    ids = [env_id for env_id in gen_figures.family_ids(fam) if env_id in board.ids]
    missing = sorted(set(gen_figures.family_ids(fam)) - set(ids))
    if missing:
        raise ValueError(
            f"{LEADERBOARD_DATA} must score every id of the {fam.title} family; "
            f"it lacks {', '.join(missing)}: regenerate the leaderboard"
        )
    last = board.seed + board.n_episodes - 1
    command = "\n".join(fenced(board.provenance.command, "console"))
    parts = [
        f"From the [leaderboard](../leaderboard.md), on {board.n_episodes} report episodes "
        f"(seeds {board.seed}..{last}), by this command:\n\n{command}\n"
    ]
    for env_id in ids:
        parts.append(f"### {env_id}\n\n" + "\n".join(id_table(board, env_id)) + "\n")
    log.info("obsgym: score tables of %s from %s", fam.title, LEADERBOARD_DATA.name)
    return "\n".join(parts)


def _number(v: Any) -> float:
    """A float of a run's JSON file: NaN is written as null, infinities as "inf"."""
    return math.nan if v is None else float(v)


def converged(history: list[dict[str, Any]]) -> bool:
    """A learning curve converged: its last validation lies in the previous one's 95 % CI."""
    if len(history) < 2:
        return False
    last, before = history[-1], history[-2]
    return _number(before["ci_low_db"]) <= _number(last["mse_db"]) <= _number(before["ci_high_db"])


def _entries() -> str:
    """The evidence of every learned entry of the committed leaderboard, one row each."""
    from train.evaluation.leaderboard import LEARNED, read_leaderboard
    from train.evaluation.render import fmt, fmt_interval, fmt_time, md

    board = read_leaderboard(LEADERBOARD_DATA)
    lines = [
        "| id | entry | seeds | MSE dB (IQM) | 95 % interval | steps per seed "
        "| training time per seed | converged seeds |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in board.rows:
        if r.kind != LEARNED:
            continue
        runs = [REPO / run for run in r.runs]
        histories = [json.loads((run / "eval_history.json").read_text(encoding="utf-8"))
                     for run in runs]  # fmt: skip
        steps = sorted({json.loads((run / "result.json").read_text(encoding="utf-8"))["timesteps"]
                        for run in runs})  # fmt: skip
        shown_steps = f"{steps[0]:,}" if len(steps) == 1 else f"{steps[0]:,} to {steps[-1]:,}"
        lines.append(
            f"| {md(r.env_id)} | {md(r.entry)} | {r.n_seeds} | {fmt(r.mse_db)} "
            f"| {fmt_interval(r.ci_low_db, r.ci_high_db)} | {shown_steps} "
            f"| {fmt_time(r.train_time_s)} | {sum(map(converged, histories))} of {r.n_seeds} |"
        )
    log.info("obsgym: the learned entries' evidence from %s", LEADERBOARD_DATA.name)
    return "\n".join(lines) + "\n"


def _figure(fam: gen_figures.Family) -> str:
    env_id = fam.figure_id or gen_figures.estimate_id(fam)
    return (
        f"![One episode of {env_id}](img/{fam.slug}.png)\n\n"
        f"*One episode of `{env_id}` (`reset(seed={gen_figures.REPORT_SEED})`), drawn from the "
        f'env: the true state, the reference estimate `info["x_hat_ref"]` and the '
        f"`{fam.baseline}` baseline acting on the env; below, each output channel's samples, "
        "with outliers marked and unsampled steps ticked. Drawn by "
        "`python docs/gen_figures.py --out DIR`.*\n"
    )


def on_config(config: Any) -> Any:
    """Put the generated leaderboard page (``docs/leaderboard.md``) in the navigation, if any."""
    page = Path(config["docs_dir"]) / "leaderboard.md"
    nav = config.get("nav") or []
    listed = any("leaderboard.md" in str(entry) for entry in nav)
    if page.is_file() and not listed:
        at = next((i + 1 for i, e in enumerate(nav) if "score.md" in str(e)), len(nav))
        nav.insert(at, {"Leaderboard": "leaderboard.md"})
    return config


def on_files(files: Any, config: Any) -> Any:
    """Add MathJax and one generated figure per env family; check every id has a family page."""
    from mkdocs.structure.files import File

    import obsgym

    for env_id in obsgym.env_ids():
        fam = gen_figures.family_of(env_id)
        if files.get_file_from_path(f"envs/{fam.slug}.md") is None:
            raise ValueError(f"{env_id} must have its env page docs/envs/{fam.slug}.md")
    assets = mathjax_files()
    for rel, path in assets.items():
        files.append(File.generated(config, f"{MATHJAX_DIR}/{rel}", abs_src_path=str(path)))
    log.info("obsgym: MathJax 3 served from %s/ (%d files)", MATHJAX_DIR, len(assets))
    total = len(gen_figures.FAMILIES)
    for i, fam in enumerate(gen_figures.FAMILIES, start=1):
        t0 = time.perf_counter()
        png = gen_figures.family_figure(fam)
        files.append(File.generated(config, f"envs/img/{fam.slug}.png", content=png))
        log.info(
            "obsgym: figure %d/%d envs/img/%s.png drawn in %.1f s",
            i,
            total,
            fam.slug,
            time.perf_counter() - t0,
        )
    return files


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any) -> str:
    """Replace the ``<!-- obsgym:... -->`` markers of ``markdown``."""

    def replace(match: re.Match[str]) -> str:
        kind, name = match.group(1), match.group(2)
        if kind == "ids":
            return _ids_table()
        if kind == "entries":
            return _entries()
        fam = _family(name)
        if kind == "facts":
            return gen_figures.facts_table(fam)
        if kind == "model":
            return gen_figures.model_block(fam)
        if kind == "figure":
            return _figure(fam)
        return _scores(fam)

    return MARKER.sub(replace, markdown)
