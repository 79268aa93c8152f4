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
    """Headless screenshot. The replay animates with software WebGL (SwiftShader), so every
    virtual-time frame costs real CPU: keep the virtual-time budget short (2.5 s ≈ 150
    frames); one retry with a fresh profile if Chromium does not finish in time."""
    for attempt in range(2):
        cmd = [
            CHROMIUM,
            *FLAGS,
            f"--user-data-dir={user_data_dir}-{attempt}",
            "--window-size=1024,700",
            "--virtual-time-budget=2500",
            f"--screenshot={png}",
            html.as_uri(),
        ]
        try:
            subprocess.run(cmd, check=True, capture_output=True, timeout=180)
            return
        except subprocess.TimeoutExpired:
            if attempt == 1:
                raise


def hue_masks(img):
    """Pixels whose colour is dominated by red, green or purple (robust to shading)."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return {
        "red": (r > g + 80) & (r > b + 80),
        "green": (g > r + 40) & (g > b + 40),
        "purple": (b > g + 40) & (r > g + 20),
    }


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
    assert img.shape[0] >= 600 and img.shape[1] >= 1000, img.shape
    masks = hue_masks(img)
    red, purple, green = (int(masks[k].sum()) for k in ("red", "purple", "green"))
    n = img.shape[0] * img.shape[1]
    assert red > 0.005 * n, f"too few red obstacle pixels ({red})"
    assert purple > 0.002 * n, f"too few purple flight pixels ({purple})"
    assert green > 20, f"too few green RRT* path pixels ({green})"
    docs = Path(__file__).resolve().parent.parent / "docs"
    if docs.is_dir():  # keep the README's screenshot current when run from a checkout
        shutil.copy(png, docs / "replay_screenshot.png")
