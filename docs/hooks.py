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
the navigation when it exists.

``OBSGYM_DOCS_EPISODES`` sets ``N`` (default 1000, the episodes of every command). A registered id
whose family has no page, or a marker naming an unknown family, fails the build.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import gen_figures

MARKER = re.compile(r"<!-- obsgym:(facts|model|figure|scores|ids)(?: (\w+))? -->")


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
        table = score(None, env_id, n_episodes=n)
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
    """Add one generated figure per env family, and check every id has a family page."""
    from mkdocs.structure.files import File

    import obsgym

    for env_id in obsgym.env_ids():
        fam = gen_figures.family_of(env_id)
        if files.get_file_from_path(f"envs/{fam.slug}.md") is None:
            raise ValueError(f"{env_id} must have its env page docs/envs/{fam.slug}.md")
    for fam in gen_figures.FAMILIES:
        files.append(
            File.generated(
                config, f"envs/img/{fam.slug}.png", content=gen_figures.family_figure(fam)
            )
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
