"""Headless Chromium (Debian's chromium and chromium-driver, installed by make setup) under
Selenium, for the operator page's test and benchmark.

The machine has no network beyond the package registries: without these flags Chromium
waits on refused connections (sign-in, component updates, QUIC probes) and hangs.
"""
from __future__ import annotations

import shutil
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage")
WINDOW = (1400, 1000)  # px: the page as it shows on a 1400-wide screen, and its screenshots


def missing() -> str | None:
    """Why the browser cannot start here (None if it can)."""
    for path in (CHROMIUM, CHROMEDRIVER):
        if not path.exists():
            return f"{path} missing: make setup installs chromium and chromium-driver"
    return None


@contextmanager
def chromium(window=WINDOW):
    """A fresh headless Chromium (its own profile directory), quit afterwards."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="hmi-chromium-")
    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for flag in FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--user-data-dir={profile}")
    options.add_argument(f"--window-size={window[0]},{window[1]}")
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def wait_for(predicate, timeout_s: float, step_s: float = 0.1, spin=None):
    """``predicate()``'s first true value within ``timeout_s`` (else its last value).

    ``spin(step_s)`` is called between tries instead of sleeping (a test's ROS node keeps
    taking its messages meanwhile).
    """
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value or time.monotonic() >= deadline:
            return value
        (spin or time.sleep)(step_s)
