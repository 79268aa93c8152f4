"""Regenerate README's replay screenshot (``docs/replay_screenshot.png``).

``python diagrams/render_replay_screenshot.py [--scenario overhang] [--duration 6]`` flies the
scenario with ``tcbf-drake fly`` into a temporary folder and screenshots its ``replay.html`` in
headless Chromium (``tcbf_drake.viz.headless_screenshot``). Tests never write into the
checkout; this script is how the picture is refreshed.
"""

import argparse
import shutil
import tempfile
from pathlib import Path

from tcbf_drake.cli import main as cli
from tcbf_drake.viz import headless_screenshot


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="overhang")
    p.add_argument("--duration", default="6")
    p.add_argument(
        "--out", default=str(Path(__file__).resolve().parents[1] / "docs" / "replay_screenshot.png")
    )
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        code = cli(
            [
                "fly",
                "--scenario",
                args.scenario,
                "--duration",
                args.duration,
                "--out",
                str(tmp / "o"),
            ]
        )
        if code:
            return code
        png = tmp / "replay.png"
        headless_screenshot(tmp / "o" / "replay.html", png, tmp / "profile")
        shutil.copy(png, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
