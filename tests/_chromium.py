"""Screenshots of a local HTML page with headless Chromium, for tests that look at a report."""

from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
)


def require_chromium() -> Path:
    """The Chromium binary, or skip the test with the reason (Debian: apt-get install chromium)."""
    if not CHROMIUM.exists():
        pytest.skip(
            f"headless Chromium is not installed at {CHROMIUM} (apt-get install -y chromium)"
        )
    return CHROMIUM


def screenshot(page: Path, png: Path, *, width: int = 1200, height: int = 1600) -> Path:
    """Render ``page`` (a local HTML file) to ``png`` at ``width`` x ``height`` CSS pixels."""
    binary = require_chromium()
    with tempfile.TemporaryDirectory(prefix="fv-chromium-") as profile:
        command = [
            str(binary),
            *_FLAGS,
            f"--user-data-dir={profile}",
            f"--screenshot={png}",
            f"--window-size={width},{height}",
            page.resolve().as_uri(),
        ]
        done = subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)
    if done.returncode != 0 or not png.exists():
        raise AssertionError(f"chromium failed ({done.returncode}): {done.stderr[-2000:]}")
    return png
