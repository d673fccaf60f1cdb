"""Screenshots and video frames of a replay page in headless Chromium (Playwright).

Needs the ``playwright`` Python package and a Chromium binary (Debian: ``chromium``); Playwright's
own browser download is not used. WebGL runs on SwiftShader (software), so no GPU is needed.

A page that fails (a script error, a page that never reports ready, a browser that does not
start) raises :class:`BrowserError` with one line saying what happened, as soon as it is known:
a script error ends the wait at once instead of after the timeout.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from pathlib import Path
from typing import Iterator

from .._io import atomic_open
from ..errors import InputError

CHROMIUM_ARGS = [
    "--no-sandbox",
    "--headless=new",
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
    "--no-first-run",
]
READY_POLL_MS = 100


class BrowserError(RuntimeError):
    """The browser could not show the replay page: the message says why, in one line."""


def chromium_path() -> str:
    """The Chromium binary: ``$CHROMIUM``, else ``chromium`` or ``chromium-browser`` on PATH."""
    for candidate in (os.environ.get("CHROMIUM"), shutil.which("chromium"), shutil.which("chromium-browser")):
        if candidate and Path(candidate).exists():
            return candidate
    raise InputError("no Chromium found: install Debian's 'chromium' or set CHROMIUM=/path/to/chromium")


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


@contextlib.contextmanager
def replay_page(page_path: str | os.PathLike, *, width: int = 960, height: int = 720,
                timeout_s: float = 60.0) -> Iterator[object]:
    """A Playwright page with the replay file opened (``file://``, no server) and ready.

    Raises
    ------
    BrowserError
        If Chromium does not start, the page raises a script error, or it is not ready within
        ``timeout_s`` (the message gives the page's own status then).
    """
    try:
        from playwright.sync_api import Error as PlaywrightError
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        raise InputError("screenshots and videos need Playwright: pip install 'ism_robot[browser]'") from exc
    page_url = Path(page_path).resolve().as_uri()
    executable = chromium_path()
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=executable, args=CHROMIUM_ARGS, headless=True)
            try:
                page = browser.new_page(viewport={"width": width, "height": height})
                errors: list[str] = []
                page.on("pageerror", lambda exc: errors.append(_one_line(exc)))
                page.goto(page_url, wait_until="load", timeout=timeout_s * 1e3)
                waited = 0.0
                while not page.evaluate("window.ismReplayReady === true"):
                    if errors:
                        raise BrowserError(f"the replay page {page_path} failed: {errors[0]}")
                    if waited >= timeout_s * 1e3:
                        status = page.evaluate("window.ismStatus || 'no status'")
                        raise BrowserError(f"the replay page {page_path} was not ready after {timeout_s:g} s "
                                           f"({status})")
                    page.wait_for_timeout(READY_POLL_MS)
                    waited += READY_POLL_MS
                yield page
                if errors:
                    raise BrowserError(f"the replay page {page_path} failed: {errors[0]}")
            finally:
                browser.close()
    except PlaywrightError as exc:
        raise BrowserError(f"headless Chromium ({executable}) failed on {page_path}: {_one_line(exc)}") from exc


def _seek(page, t: float) -> None:
    """Pause the replay at simulated time ``t`` and wait for two animation frames (the viewer
    renders the sought pose and colours)."""
    page.evaluate("t => window.ismSeek(t)", float(t))
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")


def screenshots(page_path: str | os.PathLike, times_s: list[float], out_paths: list[str | os.PathLike], *,
                width: int = 960, height: int = 720, timeout_s: float = 60.0, seek: bool = True) -> list[Path]:
    """Open a local replay file and take a PNG screenshot at each time.

    Parameters
    ----------
    page_path
        The HTML file (opened as ``file://``; no server).
    times_s
        Simulated times (the page is paused there: exact, and as quick at 9 s as at 0); without
        ``seek``, seconds of playing after the page reported ready (increasing).
    out_paths
        One PNG path per time, each written atomically.

    Raises
    ------
    BrowserError
        If the page cannot be shown (:func:`replay_page`).
    """
    written = []
    with replay_page(page_path, width=width, height=height, timeout_s=timeout_s) as page:
        start = page.evaluate("performance.now()")
        for t, out in zip(times_s, out_paths):
            if seek:
                _seek(page, t)
            else:
                remaining = t * 1e3 - (page.evaluate("performance.now()") - start)
                if remaining > 0:
                    page.wait_for_timeout(remaining)
            png = page.screenshot()
            with atomic_open(out, "wb") as handle:
                handle.write(png)
            written.append(Path(out))
    return written


def render_frames(page_path: str | os.PathLike, times_s, *, width: int = 960, height: int = 720,
                  timeout_s: float = 60.0) -> Iterator[bytes]:
    """The page paused at each simulated time in turn, as PNG bytes (a video's frames).

    Raises
    ------
    BrowserError
        If the page cannot be shown (:func:`replay_page`).
    """
    with replay_page(page_path, width=width, height=height, timeout_s=timeout_s) as page:
        for t in times_s:
            _seek(page, t)
            yield page.screenshot()
