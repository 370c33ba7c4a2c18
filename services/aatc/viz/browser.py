"""Headless Chromium for the visualiser's browser tests and ``aatc viz-bench``.

Debian's ``chromium`` and ``chromium-driver`` (``apt-get install chromium
chromium-driver``), driven by selenium.  ``open_chromium`` raises
``BrowserUnavailableError`` naming what is missing, so a test can skip with that
reason and a command can print it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

__all__ = ["CHROMEDRIVER", "CHROME_FLAGS", "CHROMIUM", "BrowserUnavailableError", "open_chromium"]

CHROMIUM = Path(os.environ.get("AATC_CHROMIUM", "/usr/bin/chromium"))
CHROMEDRIVER = Path(os.environ.get("AATC_CHROMEDRIVER", "/usr/bin/chromedriver"))
#: The flags the project runs Chromium with, plus a window size and the
#: software WebGL that headless Chromium without a GPU needs for the 3D view.
CHROME_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run",
    "--enable-unsafe-swiftshader", "--window-size=1400,860",
)  # fmt: skip


class BrowserUnavailableError(RuntimeError):
    """This machine lacks Chromium, chromedriver or selenium; the message says which."""


def open_chromium(timeout_s: float = 45.0) -> Any:
    """A selenium driver of a headless Chromium, its browser console log kept."""
    if not CHROMIUM.exists() or not CHROMEDRIVER.exists():
        raise BrowserUnavailableError(
            f"needs Debian's chromium and chromium-driver ({CHROMIUM}, {CHROMEDRIVER}): "
            "apt-get install chromium chromium-driver"
        )
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        raise BrowserUnavailableError("needs selenium: pip install -e '.[test]'") from None
    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    for flag in CHROME_FLAGS:
        opts.add_argument(flag)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    drv = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    drv.set_page_load_timeout(timeout_s)
    drv.set_script_timeout(timeout_s)
    return drv
