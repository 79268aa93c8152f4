"""The meshcat replay written by ``tcbf-drake fly`` renders in a real (headless) browser."""

import numpy as np
import pytest

from tcbf_drake.cli import main
from tcbf_drake.viz import find_chromium, headless_screenshot

CHROMIUM = find_chromium()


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
    headless_screenshot(out / "replay.html", png, tmp_path / "chromium-profile")
    img = (mpimg.imread(png) * 255).astype(np.uint8)
    assert img.shape[0] >= 600 and img.shape[1] >= 1000, img.shape
    masks = hue_masks(img)
    red, purple, green = (int(masks[k].sum()) for k in ("red", "purple", "green"))
    n = img.shape[0] * img.shape[1]
    assert red > 0.005 * n, f"too few red obstacle pixels ({red})"
    assert purple > 0.002 * n, f"too few purple flight pixels ({purple})"
    assert green > 20, f"too few green RRT* path pixels ({green})"
