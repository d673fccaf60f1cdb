"""Screenshots of a replay page in headless Chromium (Playwright), for tests and the README.

Needs the ``playwright`` Python package and a Chromium binary (Debian: ``chromium``); Playwright's
own browser download is not used. WebGL runs on SwiftShader (software), so no GPU is needed.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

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


def chromium_path() -> str:
    """The Chromium binary: ``$CHROMIUM``, else ``chromium`` or ``chromium-browser`` on PATH."""
    for candidate in (os.environ.get("CHROMIUM"), shutil.which("chromium"), shutil.which("chromium-browser")):
        if candidate and Path(candidate).exists():
            return candidate
    raise InputError("no Chromium found: install Debian's 'chromium' or set CHROMIUM=/path/to/chromium")


def screenshots(page_path: str | os.PathLike, times_s: list[float], out_paths: list[str | os.PathLike], *,
                width: int = 960, height: int = 720, timeout_s: float = 60.0, seek: bool = False) -> list[Path]:
    """Open a local HTML file and take a screenshot at each time after the scene is ready.

    Parameters
    ----------
    page_path
        The HTML file (opened as ``file://``; no server).
    times_s
        Seconds after the page reported ready (increasing); with ``seek``, simulated times.
    out_paths
        One PNG path per time.
    seek
        Pause the replay at each simulated time (the page's ``window.ismSeek``) instead of
        waiting for the animation to get there: exact, and as quick at 9 s as at 0.
    """
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        raise InputError("screenshots need Playwright: pip install playwright") from exc
    page_url = Path(page_path).resolve().as_uri()
    written = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": width, "height": height})
            page.goto(page_url, wait_until="load", timeout=timeout_s * 1e3)
            page.wait_for_function("window.ismReplayReady === true", timeout=timeout_s * 1e3)
            start = page.evaluate("performance.now()")
            for t, out in zip(times_s, out_paths):
                if seek:
                    page.evaluate("t => window.ismSeek(t)", t)
                    # two animation frames: the viewer renders the sought pose and colours
                    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
                else:
                    remaining = t * 1e3 - (page.evaluate("performance.now()") - start)
                    if remaining > 0:
                        page.wait_for_timeout(remaining)
                page.screenshot(path=str(out))
                written.append(Path(out))
        finally:
            browser.close()
    return written
