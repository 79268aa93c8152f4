"""The meshcat replay written by ``tcbf-drake fly`` renders in a real (headless) browser: at
two times mid-flight it shows the obstacles, their inflated shells, the orange nominal vehicle
and the filtered flight, and the picture changes between the two times.

Everything is written into pytest's temporary folder.
"""

import numpy as np
import pytest

from tcbf_drake.cli import main
from tcbf_drake.viz import OVERLAY_LEGEND, OVERLAY_WIDTH, find_chromium, headless_screenshot

CHROMIUM = find_chromium()
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        CHROMIUM is None,
        reason="headless Chromium not installed: "
        "apt-get install chromium (Debian) to run the browser test",
    ),
]
TIMES = (6.0, 9.0)  # [s] head_on: the flights have parted at both
#: [px] the legend overlay's corner (bottom left): at most OVERLAY_WIDTH wide, 16 px a line
#: (a long label wraps once).
LEGEND_BOX = (OVERLAY_WIDTH + 10, 20 * len(OVERLAY_LEGEND) + 40)


def scene(img):
    """``img`` with the legend overlay's corner blanked (grey: no hue), so that the scene's
    pixels are counted without the legend's swatches."""
    out = img.copy()
    w, h = LEGEND_BOX
    out[-h:, :w] = 128
    return out


def hue_masks(img):
    """Pixels by dominant hue (robust to meshcat's shading, which darkens every colour)."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    orange = (r > 110) & (r > g + 30) & (g > b + 20)
    return {
        "red": (r > g + 20) & (r > b + 15) & ~orange,  # translucent, dark under the shells
        "orange": orange,
        "cyan": (g > r + 25) & (b > r + 25),
        "blue_or_purple": (b > g + 40) & (b > 60),
    }


@pytest.fixture(scope="module")
def screenshots(tmp_path_factory):
    import matplotlib.image as mpimg

    tmp = tmp_path_factory.mktemp("browser")
    out = tmp / "out"
    assert main(["fly", "--scenario", "head_on", "--duration", "10", "--out", str(out)]) == 0
    images = []
    for k, t in enumerate(TIMES):
        png = tmp / f"replay_{k}.png"
        headless_screenshot(out / "replay.html", png, tmp / f"profile-{k}", at_time=t)
        images.append((mpimg.imread(png)[..., :3] * 255).astype(np.uint8))
    return images


def test_both_vehicles_and_the_shells_are_visible(screenshots):
    for img, t in zip(screenshots, TIMES, strict=True):
        assert img.shape[0] >= 600 and img.shape[1] >= 1000, img.shape
        n = img.shape[0] * img.shape[1]
        masks = hue_masks(scene(img))
        count = {k: int(v.sum()) for k, v in masks.items()}
        assert count["red"] > 0.005 * n, f"t={t}: too few red obstacle pixels {count}"
        assert count["cyan"] > 0.005 * n, f"t={t}: too few inflated-shell pixels {count}"
        assert count["orange"] > 40, f"t={t}: the orange nominal vehicle is not visible {count}"
        assert count["blue_or_purple"] > 100, f"t={t}: the filtered flight is not visible {count}"


def test_the_scene_changes_between_two_times(screenshots):
    a, b = (scene(img) for img in screenshots)
    changed = np.abs(a.astype(int) - b.astype(int)).sum(axis=2) > 60
    assert changed.sum() > 500, f"only {changed.sum()} pixels changed between t={TIMES}"
    # the orange nominal vehicle (and its pin) moved: pixels orange in one frame and not in
    # the other (issue 27's criterion: at least 80)
    oa, ob = (hue_masks(scene(img))["orange"] for img in screenshots)
    moved = int((oa ^ ob).sum())
    assert moved >= 80, f"the nominal vehicle did not move on screen ({moved} px changed)"


def test_the_legend_is_on_the_page(screenshots):
    """The overlay's corner: a light box with the swatches (orange, magenta) drawn in it."""
    w, h = LEGEND_BOX
    for img in screenshots:
        corner = img[-h:, :w].astype(int)
        light = (corner.min(axis=2) > 215).sum()
        assert light > 0.3 * corner.shape[0] * corner.shape[1] * 0.5, light
        masks = hue_masks(img[-h:, :w])
        assert masks["orange"].sum() >= 60, "no orange swatch in the legend"
        r, g, b = (corner[..., i] for i in range(3))
        assert ((r > 200) & (b > 200) & (g < 60)).sum() >= 60, "no magenta swatch"
