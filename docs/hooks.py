"""MkDocs hooks: the generated parts of the site (figures, tables, scores), made at build time.

Markers in the Markdown sources are replaced when a page is built:

- ``<!-- obsgym:facts FAMILY -->``: per id of the family, its spaces, horizon and
  registered keyword arguments (from ``gym.make``);
- ``<!-- obsgym:model FAMILY -->``: the nominal model of the family's scenario;
- ``<!-- obsgym:figure FAMILY -->``: one episode drawn from the env
  (``docs/gen_figures.py``), added to the site as ``envs/img/<family>.png``;
- ``<!-- obsgym:scores FAMILY -->``: every applicable baseline and bound on the family's
  Estimate id, as ``obsgym score --env ID --episodes N`` prints it (the table of the
  scoring engine, :func:`train.evaluation.engine.score_id`);
- ``<!-- obsgym:ids -->``: the table of every registered id (``obsgym list --markdown``).

The leaderboard page ``docs/leaderboard.md`` (written by ``obsgym leaderboard``) joins
the navigation when it exists. The site carries its own math renderer: MathJax 3's files,
from the ``django-static-mathjax`` package of the ``docs`` extra (:func:`mathjax_files`),
are copied to ``assets/mathjax/``, so equations render without a network.

Each generated figure and score table is logged as it is made (mkdocs' ``INFO`` lines).

``OBSGYM_DOCS_EPISODES`` sets ``N`` (default 1000, the episodes of every command). A registered id
whose family has no page, or a marker naming an unknown family, fails the build.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import re
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import gen_figures

MARKER = re.compile(r"<!-- obsgym:(facts|model|figure|scores|ids)(?: (\w+))? -->")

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


def _episodes() -> int:
    text = os.environ.get("OBSGYM_DOCS_EPISODES", "1000")
    if not text.isdigit() or int(text) < 2:
        raise ValueError(f"OBSGYM_DOCS_EPISODES must be an integer >= 2; got {text!r}")
    return int(text)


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
    from train.evaluation.score import score

    n = _episodes()
    parts = []
    for env_id in gen_figures.family_ids(fam):
        if "Estimate" not in env_id:
            continue
        t0 = time.perf_counter()
        table = score(None, env_id, n_episodes=n)
        log.info(
            "obsgym: scored the baselines on %s (%d episodes) in %.1f s",
            env_id,
            n,
            time.perf_counter() - t0,
        )
        command = f"obsgym score --env {env_id} --episodes {n}"
        parts.append(f"```console\n{command}\n```\n\n{table.to_markdown()}\n")
    return "\n".join(parts)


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
        fam = _family(name)
        if kind == "facts":
            return gen_figures.facts_table(fam)
        if kind == "model":
            return gen_figures.model_block(fam)
        if kind == "figure":
            return _figure(fam)
        return _scores(fam)

    return MARKER.sub(replace, markdown)
