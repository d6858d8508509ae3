"""A built documentation site, served on the loopback and opened in headless Chromium.

:class:`SiteBrowser` serves a folder over HTTP on ``127.0.0.1`` (as ``mkdocs serve``
would; a page opened from ``file://`` may not load its fonts or its search worker) and
drives the system Chromium through its chromedriver (selenium; nothing is downloaded).
:meth:`SiteBrowser.check` opens one page, waits for MathJax to typeset it and returns
what a reader would see: the TeX left unrendered, the images that failed to load, the
console errors, and a screenshot.
"""

from __future__ import annotations

import functools
import http.server
import shutil
import threading
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

__all__ = ["BROWSER_PACKAGES", "PageCheck", "SiteBrowser", "find_browser"]

#: The distribution's packages that bring the browser and its driver (Debian).
BROWSER_PACKAGES = "chromium chromium-driver"

#: Runs in the page once it has loaded: waits for MathJax, then reports what shows.
_INSPECT = r"""
const done = arguments[arguments.length - 1];
function skipped(node) {
  for (let el = node.parentElement; el; el = el.parentElement) {
    if (["PRE", "CODE", "SCRIPT", "STYLE", "MJX-CONTAINER"].includes(el.tagName)) return true;
  }
  return false;
}
function inspect() {
  const raw = [];
  const walker = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
  for (let node = walker.nextNode(); node; node = walker.nextNode()) {
    const text = node.nodeValue;
    const delimited = /\\\(|\\\)|\\\[|\\\]|\$\$/.test(text);
    if (delimited && !skipped(node)) raw.push(text.trim().slice(0, 120));
  }
  const math = document.querySelectorAll(".arithmatex");
  const first = math.length ? math[0] : null;
  if (first) first.scrollIntoView({block: "center"});
  return {
    title: document.title,
    math: math.length,
    rendered: document.querySelectorAll(".arithmatex mjx-container").length,
    // TeX MathJax could not parse, and undefined macros (drawn as their own red name)
    merrors: Array.from(document.querySelectorAll("mjx-merror"), e => e.textContent.slice(0, 120))
      .concat(Array.from(document.querySelectorAll("mjx-assistive-mml"), e => e.textContent)
        .filter(t => t.includes("\\")).map(t => t.slice(0, 120))),
    raw: raw,
    images: Array.from(document.images, i => ({src: i.currentSrc || i.src,
                                               ok: i.complete && i.naturalWidth > 0})),
    mathjax: Boolean(window.MathJax && window.MathJax.version),
  };
}
if (window.MathJax && MathJax.startup && MathJax.startup.promise) {
  MathJax.startup.promise.then(() => done(inspect()), err => done({error: String(err)}));
} else {
  done(inspect());
}
"""


@dataclass(frozen=True)
class PageCheck:
    """What one page shows in the browser.

    Attributes
    ----------
    url : str
        The page opened.
    title : str
        Its ``<title>``.
    math : int
        Its math elements (``pymdownx.arithmatex`` spans and blocks).
    rendered : int
        Those MathJax typeset.
    math_errors : tuple of str
        TeX that MathJax could not parse or whose macro it does not know, as it shows.
    raw_tex : tuple of str
        Text outside code that still holds a TeX delimiter (``\\(``, ``\\[``, ``$$``).
    images : int
        Its ``<img>`` elements.
    broken_images : tuple of str
        The sources of those that did not load.
    console_errors : tuple of str
        The browser console's errors (scripts, failed loads).
    screenshot : Path
        The PNG taken once the math was typeset, scrolled to the first equation.
    """

    url: str
    title: str
    math: int
    rendered: int
    math_errors: tuple[str, ...]
    raw_tex: tuple[str, ...]
    images: int
    broken_images: tuple[str, ...]
    console_errors: tuple[str, ...]
    screenshot: Path


def find_browser() -> tuple[str, str] | None:
    """The paths of the system Chromium and its chromedriver, or ``None`` if either is absent."""
    browser = next(
        (p for p in map(shutil.which, ("chromium", "chromium-browser")) if p is not None), None
    )
    driver = shutil.which("chromedriver")
    return (browser, driver) if browser and driver else None


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: Any) -> None:
        """Serve without a log line per request."""


class SiteBrowser:
    """Serve ``site`` on the loopback and open its pages in headless Chromium.

    Parameters
    ----------
    site : Path
        A built site (``mkdocs build``).
    screenshots : Path
        Where the screenshots go (created).
    browser, driver : str
        The Chromium and chromedriver executables (:func:`find_browser`).
    """

    def __init__(self, site: Path, screenshots: Path, browser: str, driver: str) -> None:
        self.site, self.screenshots = Path(site), Path(screenshots)
        self.browser, self.driver_path = browser, driver
        self._server: http.server.ThreadingHTTPServer | None = None
        self._driver: Any = None

    def __enter__(self) -> SiteBrowser:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service

        self.screenshots.mkdir(parents=True, exist_ok=True)
        handler = functools.partial(_QuietHandler, directory=str(self.site))
        self._server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        threading.Thread(target=self._server.serve_forever, daemon=True).start()
        options = webdriver.ChromeOptions()
        options.binary_location = self.browser
        for arg in (
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--window-size=1280,1000",
        ):
            options.add_argument(arg)
        options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
        try:
            self._driver = webdriver.Chrome(
                service=Service(executable_path=self.driver_path), options=options
            )
        except BaseException:
            self._stop_server()
            raise
        self._driver.set_page_load_timeout(120)
        self._driver.set_script_timeout(120)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._driver is not None:
            self._driver.quit()
        self._stop_server()

    def _stop_server(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None

    @property
    def base_url(self) -> str:
        """The served site's root URL, ``http://127.0.0.1:PORT/``."""
        assert self._server is not None, "SiteBrowser is used inside a with block"
        return f"http://127.0.0.1:{self._server.server_address[1]}/"

    def check(self, page: str) -> PageCheck:
        """Open ``page`` (a path under the site, ``"baselines/"``) and report what it shows."""
        assert self._driver is not None, "SiteBrowser is used inside a with block"
        url = self.base_url + page
        self._driver.get_log("browser")  # drop the entries of the pages before
        self._driver.get(url)
        seen = self._driver.execute_async_script(_INSPECT)
        if "error" in seen:
            raise RuntimeError(f"{url}: MathJax failed to start: {seen['error']}")
        shot = self.screenshots / (page.strip("/").replace("/", "_") or "index")
        shot = shot.with_suffix(".png")
        self._driver.save_screenshot(str(shot))
        errors = tuple(
            e["message"] for e in self._driver.get_log("browser") if e["level"] == "SEVERE"
        )
        if not seen["mathjax"] and seen["math"]:
            errors += (f"{url}: the page has math but MathJax did not load",)
        return PageCheck(
            url=url,
            title=seen["title"],
            math=seen["math"],
            rendered=seen["rendered"],
            math_errors=tuple(seen["merrors"]),
            raw_tex=tuple(seen["raw"]),
            images=len(seen["images"]),
            broken_images=tuple(i["src"] for i in seen["images"] if not i["ok"]),
            console_errors=errors,
            screenshot=shot,
        )
