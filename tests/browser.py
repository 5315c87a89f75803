"""Headless Chromium for the visual tests: pages from file://, their console and requests.

Debian's ``chromium`` package driven by Playwright's Python package through
``executable_path`` (no browser download). Tests that need it skip, saying what to install,
when either is missing.
"""

from __future__ import annotations

import io
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run",
    "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
]
VIEWPORT = {"width": 900, "height": 600}


def chromium_executable() -> str | None:
    for candidate in (os.environ.get("CHROMIUM"), shutil.which("chromium"),
                      "/usr/bin/chromium"):
        if candidate and Path(candidate).is_file():
            return candidate
    return None


@dataclass
class PageLog:
    """What a page said and asked for while it was open."""

    errors: list[str] = field(default_factory=list)
    outside_requests: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)


class Browser:
    """One Chromium for a test session; each :meth:`open` gets a fresh page and log."""

    def __init__(self):
        try:
            from playwright.sync_api import sync_playwright
        except ImportError:
            pytest.skip("playwright is not installed (pip install playwright; no browser "
                        "download is needed, the system chromium is used)")
        executable = chromium_executable()
        if executable is None:
            pytest.skip("chromium is not installed (apt-get install -y chromium)")
        self._profile = tempfile.TemporaryDirectory(prefix="chromium-profile-")
        self._playwright = sync_playwright().start()
        self.context = self._playwright.chromium.launch_persistent_context(
            self._profile.name, executable_path=executable, headless=True,
            args=CHROMIUM_ARGS, viewport=VIEWPORT)
        self.context.route("**/*", self._route)
        self._log: PageLog | None = None

    def _route(self, route):
        url = route.request.url
        if self._log is not None:
            self._log.requests.append(url)
        if url.startswith("file://"):
            route.continue_()
        else:
            if self._log is not None:
                self._log.outside_requests.append(url)
            route.abort()

    def open(self, path: Path, settle_ms: int = 800):
        """Open ``path`` from file:// and wait until it has loaded and rendered."""
        log = PageLog()
        self._log = log
        page = self.context.new_page()
        page.on("console", lambda m: log.errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: log.errors.append(f"uncaught: {e}"))
        page.goto(Path(path).resolve().as_uri(), wait_until="load")
        page.wait_for_timeout(settle_ms)
        return page, log

    def close(self):
        self.context.close()
        self._playwright.stop()
        self._profile.cleanup()


def screenshot_pixels(page) -> np.ndarray:
    """The page's screenshot as an (h, w, 3) float array in [0, 1]."""
    import matplotlib.image

    rgba = matplotlib.image.imread(io.BytesIO(page.screenshot()), format="png")
    return np.asarray(rgba)[..., :3]
