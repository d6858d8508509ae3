"""The documentation site builds strictly, and its pages keep their promises.

``mkdocs build --strict`` fails on a broken link, a missing page, an unresolved API
reference or a generated part (``docs/hooks.py``) that cannot be made. The Python blocks
of the pages run as written, every registered id has its env page with a figure drawn
from the env, and no page speaks of the project's own bookkeeping.

The built site works offline: it fetches nothing from another host, and headless
Chromium (:mod:`site_browser`) shows its pages with their equations typeset, their
images loaded and no console error. Without Chromium and chromedriver those tests skip,
unless ``OBSGYM_REQUIRE_BROWSER=1`` (as CI sets it) makes them fail.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import re
import subprocess
import sys
from html import escape as html_escape
from pathlib import Path

import pytest

import obsgym
from train.evaluation.render import fmt

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
sys.path.insert(0, str(DOCS))

import gen_figures  # noqa: E402
from site_browser import BROWSER_PACKAGES, PageCheck, SiteBrowser, find_browser  # noqa: E402

#: What no page may say: the project's bookkeeping and machine paths.
FORBIDDEN = re.compile(
    r"\bissues? \d+|\brounds? \d+|\bsessions?\b|\bthe lead\b|/work/|/tmp/|"
    r"algorithms\.md|architecture\.md|results\.md",
    re.IGNORECASE,
)


def _pages() -> list[Path]:
    return sorted(DOCS.rglob("*.md"))


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """The site built by ``mkdocs build --strict``, and what the build logged."""
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "MPLBACKEND": "Agg"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env=env,
        timeout=1200,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-5000:]
    return out, proc.stderr


@pytest.fixture(scope="module")
def site(built: tuple[Path, str]) -> Path:
    return built[0]


@pytest.mark.slow
def test_the_build_logs_each_figure_and_score_table_as_it_makes_them(
    built: tuple[Path, str],
) -> None:
    log = built[1]
    total = len(gen_figures.FAMILIES)
    at = [log.index(f"obsgym: figure {i}/{total} envs/img/{fam.slug}.png drawn in ")
          for i, fam in enumerate(gen_figures.FAMILIES, start=1)]  # fmt: skip
    assert at == sorted(at)
    for fam in gen_figures.FAMILIES:
        assert f"obsgym: score tables of {fam.title} from leaderboard.json" in log, fam.title
    assert "obsgym: MathJax 3 served from assets/mathjax/" in log


@pytest.mark.slow
def test_the_site_builds_strictly_with_every_page(site: Path) -> None:
    for page in _pages():
        rel = page.relative_to(DOCS).with_suffix("")
        html = site / ("index.html" if rel.name == "index" and rel.parent == Path(".") else "")
        if rel.name == "index":
            html = site / rel.parent / "index.html"
        else:
            html = site / rel / "index.html"
        assert html.is_file(), f"{page} was not built"
    assert not (site / "hooks.py").exists() and not (site / "gen_figures.py").exists()


#: The committed leaderboard data the env pages' tables come from.
BOARD = json.loads((DOCS / "leaderboard" / "leaderboard.json").read_text(encoding="utf-8"))


def _anchor(env_id: str) -> str:
    """The id mkdocs gives the heading ``### <env_id>``."""
    return re.sub(r"[^\w\- ]", "", env_id.lower()).replace(" ", "-")


def _number(v: object) -> float:
    return math.nan if v is None else float(v)  # type: ignore[arg-type]


@pytest.mark.slow
def test_every_id_has_its_env_page_with_figure_and_scores(site: Path) -> None:
    for env_id in obsgym.env_ids():
        fam = gen_figures.family_of(env_id)
        html = (site / "envs" / fam.slug / "index.html").read_text(encoding="utf-8")
        assert env_id in html, env_id
        png = site / "envs" / "img" / f"{fam.slug}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png
        assert f"img/{fam.slug}.png" in html
        # its score table is the committed leaderboard's: every row with its number
        section = html[html.index(f'id="{_anchor(env_id)}"'):]
        section = section[: section.find("<h3", 1) if "<h3" in section[1:] else len(section)]
        rows = [r for r in BOARD["rows"] if r["env_id"] == env_id]
        assert any(r["kind"] == "baseline" for r in rows), env_id
        for r in rows:
            assert f"<td>{html_escape(r['entry'])}</td>" in section, (env_id, r["entry"])
            assert f"<td>{fmt(_number(r['mse_db']))}</td>" in section, (env_id, r["entry"])
        assert BOARD["provenance"]["command"] in html
        assert "kalman_oracle" in html if "Mismatch" in env_id else True
    for section in (
        "Action space",
        "Observation space",
        "Reward",
        "Starting state",
        "Episode end",
        "Arguments",
        "Info keys",
        "Baselines",
        "How to cite",
        "Version history",
    ):
        for fam in gen_figures.FAMILIES:
            text = (DOCS / "envs" / f"{fam.slug}.md").read_text(encoding="utf-8")
            assert f"## {section}" in text, (fam.slug, section)
            assert "(../index.md#cite-obsgym)" in text, fam.slug


@pytest.mark.slow
def test_built_pages_do_not_speak_of_bookkeeping(site: Path) -> None:
    for html in sorted(site.rglob("*.html")):
        text = re.sub(r"<[^>]+>", " ", html.read_text(encoding="utf-8"))
        hit = FORBIDDEN.search(text)
        assert hit is None, (
            f"{html.relative_to(site)}: {text[max(0, hit.start() - 80) : hit.end() + 80]!r}"
        )


def test_sources_do_not_speak_of_bookkeeping() -> None:
    for page in [*_pages(), ROOT / "README.md", *sorted((ROOT / "examples").glob("*.py"))]:
        hit = FORBIDDEN.search(page.read_text(encoding="utf-8"))
        assert hit is None, f"{page.name}: {hit.group(0)!r}"


def test_every_script_a_page_runs_exists() -> None:
    for page in [*_pages(), ROOT / "README.md"]:
        for script in re.findall(r"python3? ([\w./-]+\.py)", page.read_text(encoding="utf-8")):
            assert (ROOT / script).is_file(), f"{page.name} runs {script}, which does not exist"


def test_the_built_site_is_not_committed() -> None:
    ignored = (ROOT / ".gitignore").read_text(encoding="utf-8").split()
    assert "site/" in ignored
    assert not (ROOT / "site").exists() or subprocess.run(
        ["git", "ls-files", "site"], cwd=ROOT, capture_output=True, text=True, check=False
    ).stdout.strip() == ""


def test_the_measurement_logs_are_gone() -> None:
    assert not (DOCS / "results.md").exists()


def test_an_id_without_its_family_page_or_a_bad_marker_fails_the_build() -> None:
    import hooks

    class NoPages:
        def get_file_from_path(self, path: str) -> None:
            return None

    with pytest.raises(ValueError, match=r"obsgym/LTIEstimate-v0 must have its env page"):
        hooks.on_files(NoPages(), None)
    with pytest.raises(ValueError, match="an obsgym marker must name a family"):
        hooks.on_page_markdown("<!-- obsgym:figure Nope -->", None, None, None)


def test_a_learning_curve_converged_when_its_last_point_is_in_the_one_before() -> None:
    import hooks

    def point(db: float, lo: float, hi: float) -> dict[str, float]:
        return {"mse_db": db, "ci_low_db": lo, "ci_high_db": hi}

    assert hooks.converged([point(3.0, 2.0, 4.0), point(1.0, 0.0, 2.0), point(0.9, 0.5, 1.3)])
    assert not hooks.converged([point(1.0, 0.9, 1.1), point(0.5, 0.4, 0.6)])  # still falling
    assert not hooks.converged([point(1.0, 0.0, 2.0)])  # one point is no curve
    diverged = {"mse_db": "inf", "ci_low_db": "inf", "ci_high_db": "inf"}  # as the JSON has it
    assert not hooks.converged([point(1.0, 0.0, 2.0), diverged])
    assert not hooks.converged([diverged, point(1.0, 0.0, 2.0)])


@pytest.mark.slow
def test_the_learned_page_gives_every_entry_of_the_leaderboard(site: Path) -> None:
    html = (site / "learned" / "index.html").read_text(encoding="utf-8")
    learned = [r for r in BOARD["rows"] if r["kind"] == "learned"]
    assert learned
    for r in learned:
        row = f"<td>{r['env_id']}</td>\n<td>{html_escape(r['entry'])}</td>\n<td>{r['n_seeds']}</td>"
        assert row in html, r["entry"]
        assert f"<td>{fmt(r['mse_db'])}</td>" in html


def test_a_leaderboard_page_joins_the_navigation(tmp_path: Path) -> None:
    import hooks

    nav = [{"Home": "index.md"}, {"Score your own estimator": "score.md"}, {"Sweeps": "sweeps.md"}]
    config = {"docs_dir": str(tmp_path), "nav": [dict(e) for e in nav]}
    assert hooks.on_config(config)["nav"] == nav  # no page, no entry
    (tmp_path / "leaderboard.md").write_text("# Leaderboard\n", encoding="utf-8")
    assert hooks.on_config(config)["nav"][2] == {"Leaderboard": "leaderboard.md"}
    assert len(hooks.on_config(config)["nav"]) == 4  # listed once


#: A page's Python block; a fence that names a file (```` ```python title="my_estimators.py" ````)
#: holds a module the reader saves, which the page's later blocks import.
PYTHON_BLOCK = re.compile(r'```python(?: title="(\w+\.py)")?\n(.*?)```', re.S)


def _python_blocks() -> list[tuple[str, str, str]]:
    """Every Python block of the pages: (page, file name or "", code)."""
    blocks = []
    for page in _pages():
        for title, code in PYTHON_BLOCK.findall(page.read_text(encoding="utf-8")):
            blocks.append((page.relative_to(DOCS).as_posix(), title, code))
    return blocks


def _import_saved_module(
    folder: Path, title: str, code: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Save a page's module block as ``folder/title`` and import it, as a reader would.

    Importing must do nothing: no output, no env made, nothing scored.
    """
    import gymnasium

    import train.evaluation.score

    (folder / title).write_text(code, encoding="utf-8")
    name = Path(title).stem
    sys.modules.pop(name, None)

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError(f"importing {title} must only define its estimators")

    with monkeypatch.context() as patch:
        patch.setattr(gymnasium, "make", refuse)
        patch.setattr(train.evaluation.score, "score", refuse)
        module = importlib.import_module(name)
    monkeypatch.setitem(sys.modules, name, module)  # removed again after the test


def _run_page(
    page: str,
    folder: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> str:
    """Run the blocks of ``page`` in order in one namespace, as a reader would; the output."""
    monkeypatch.syspath_prepend(str(folder))
    monkeypatch.chdir(ROOT)  # the pages name files of the repository (agents/...)
    scope: dict[str, object] = {"__name__": "docs"}
    printed = []
    for _, title, code in (b for b in _python_blocks() if b[0] == page):
        if title:
            _import_saved_module(folder, title, code, monkeypatch)
            assert capsys.readouterr().out == "", f"importing {title} of {page} prints nothing"
            continue
        exec(compile(code, page, "exec"), scope)
        out = capsys.readouterr().out
        assert out.strip(), f"every block of {page} prints its result"
        printed.append(out)
    return "".join(printed)


@pytest.mark.parametrize("page", sorted({p for p, _, _ in _python_blocks()}))
def test_python_blocks_of_each_page_run_in_order(
    page: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A page's blocks share one namespace, as a reader running them in order would."""
    _run_page(page, tmp_path, capsys, monkeypatch)


def test_score_tutorial_prints_its_claims(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from train.commands.scoring import load_estimator

    out = _run_page("score.md", tmp_path, capsys, monkeypatch)
    # The kalman_ss runner scores as the kalman_ss row; the untrained PPO is worse than kalman.
    assert out.count("True") >= 2, out
    assert re.search(r"mmae closes \d+ % of the gap", out)
    # The page's module is what its command line names: obsgym score loads the saved file.
    (module,) = [t for p, t, _ in _python_blocks() if p == "score.md" and t]
    command = "obsgym score --estimator my_estimators.py:my_observer"
    assert module == "my_estimators.py" and command in (DOCS / "score.md").read_text()
    assert load_estimator(f"{tmp_path / module}:my_observer").__name__ == "my_observer"


def test_consistency_page_prints_what_it_says(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    out = _run_page("consistency.md", tmp_path, capsys, monkeypatch)
    page = (DOCS / "consistency.md").read_text(encoding="utf-8")
    for claim in re.findall(r"It prints `([^`]+)`", page):
        assert claim in out, (claim, out)
    assert "ANEES 9.93 (overconfident)" in out


def test_agents_page_prints_what_it_says_and_what_evaluate_prints(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The plain-Python loading of a committed agent scores as the page and the CLI say."""
    from train.evaluation.evaluate import evaluate_run
    from train.evaluation.runs import load_run
    from train.sb3.rollout import summarize

    out = _run_page("agents.md", tmp_path, capsys, monkeypatch).split()
    page = (DOCS / "agents.md").read_text(encoding="utf-8")
    for printed in out[::2]:  # "<number> dB" lines
        assert f"`{printed} dB`" in page, (printed, out)
    run = load_run(ROOT / "agents/obsgym_LTIEstimate-v0/gru_0_20261225-063847")
    cli = f"{summarize(evaluate_run(run, 100))['mse_db']:+.3f}"
    assert cli == out[2] and f"MSE {cli} dB vs mse_ref" in page


# ------------------------------------------------------------------ the site offline
#: The pages opened in the browser: the equations, an env page (math and its figure) and
#: the leaderboard (its figures).
BROWSER_PAGES = ("baselines/", "envs/lti/", "leaderboard/")

#: A reference to another host: what a page would fetch when it is viewed.
REMOTE = re.compile(r"""<(?:script|link|img|iframe)\b[^>]*\b(?:src|href)=["']?(?:https?:)?//""")


@pytest.mark.slow
def test_the_built_site_fetches_nothing_from_another_host(site: Path) -> None:
    for html in sorted(site.rglob("*.html")):
        hit = REMOTE.search(html.read_text(encoding="utf-8"))
        assert hit is None, f"{html.relative_to(site)} loads {hit.group(0)!r} when viewed"
    assert (site / "assets" / "mathjax" / "tex-mml-chtml.js").is_file()
    assert sorted((site / "assets" / "mathjax" / "output" / "chtml" / "fonts").rglob("*.woff"))


@pytest.fixture(scope="module")
def browser() -> tuple[str, str]:
    """The system Chromium and chromedriver; a skip without them, a failure if CI needs them."""
    found = find_browser()
    if found is None:
        message = (
            "headless Chromium and chromedriver are needed to open the built site "
            f"(apt-get install -y {BROWSER_PACKAGES})"
        )
        if os.environ.get("OBSGYM_REQUIRE_BROWSER") == "1":
            pytest.fail(f"OBSGYM_REQUIRE_BROWSER=1 but {message}", pytrace=False)
        pytest.skip(message)
    return found


@pytest.fixture(scope="module")
def browsed(
    browser: tuple[str, str], site: Path, tmp_path_factory: pytest.TempPathFactory
) -> dict[str, PageCheck]:
    """The pages of :data:`BROWSER_PAGES` as headless Chromium shows them."""
    assert (DOCS / "leaderboard.md").is_file(), "the leaderboard page is part of the site"
    shots = tmp_path_factory.mktemp("screenshots")
    with SiteBrowser(site, shots, *browser) as chromium:
        return {page: chromium.check(page) for page in BROWSER_PAGES}


@pytest.mark.slow
def test_the_browser_shows_typeset_math_not_tex(
    browsed: dict[str, PageCheck], capsys: pytest.CaptureFixture[str]
) -> None:
    with capsys.disabled():
        for check in browsed.values():
            print(f"\nscreenshot of {check.url}: {check.screenshot}")
    for page, check in browsed.items():
        assert check.screenshot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", check.screenshot
        assert check.rendered == check.math, f"{page}: {check.rendered} of {check.math} typeset"
        assert check.raw_tex == (), f"{page} shows TeX delimiters: {check.raw_tex[:3]}"
        assert check.math_errors == (), f"{page} shows TeX errors: {check.math_errors[:3]}"
    assert browsed["baselines/"].math > 50 and browsed["envs/lti/"].math > 5


@pytest.mark.slow
def test_the_browser_loads_every_image(browsed: dict[str, PageCheck]) -> None:
    for page, check in browsed.items():
        assert check.broken_images == (), f"{page}: images not loaded {check.broken_images}"
    assert browsed["envs/lti/"].images >= 1 and browsed["leaderboard/"].images >= 1


@pytest.mark.slow
def test_the_browser_console_has_no_error(browsed: dict[str, PageCheck]) -> None:
    for page, check in browsed.items():
        assert check.console_errors == (), f"{page}: {check.console_errors}"
