"""The meshcat replay written by ``tcbf-drake fly`` renders in a real (headless) browser."""

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tcbf_drake.cli import main

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
]


def screenshot(html, png, user_data_dir):
    subprocess.run(
        [
            CHROMIUM,
            *FLAGS,
            f"--user-data-dir={user_data_dir}",
            "--window-size=1280,800",
            "--virtual-time-budget=8000",
            f"--screenshot={png}",
            html.as_uri(),
        ],
        check=True,
        capture_output=True,
        timeout=120,
    )


def colour_fraction(img, rgb, tol=60):
    d = np.abs(img[..., :3].astype(int) - np.array(rgb)[None, None, :]).max(axis=2)
    return float(np.mean(d < tol))


@pytest.mark.slow
@pytest.mark.skipif(
    CHROMIUM is None,
    reason="headless Chromium not installed: "
    "apt-get install chromium (Debian) to run the browser test",
)
def test_replay_renders_obstacles_and_paths(tmp_path):
    import matplotlib.image as mpimg

    out = tmp_path / "out"
    assert main(["fly", "--scenario", "overhang", "--duration", "6", "--out", str(out)]) == 0
    png = tmp_path / "replay.png"
    screenshot(out / "replay.html", png, tmp_path / "chromium-profile")
    img = (mpimg.imread(png) * 255).astype(np.uint8)
    assert img.shape[0] >= 600 and img.shape[1] >= 1000
    red = colour_fraction(img, (200, 20, 20))  # obstacles
    purple = colour_fraction(img, (120, 60, 190))  # filtered flight (semi-transparent)
    green = colour_fraction(img, (0, 190, 0), tol=70)  # RRT* path (a thin line)
    assert red > 0.005, f"no red obstacle pixels ({red:.4f})"
    assert purple > 0.002, f"no purple flight pixels ({purple:.5f})"
    assert green * img.shape[0] * img.shape[1] > 30, f"no green path pixels ({green:.6f})"
    docs = Path(__file__).resolve().parent.parent / "docs"
    if docs.is_dir():  # keep the README's screenshot current when run from a checkout
        shutil.copy(png, docs / "replay_screenshot.png")
