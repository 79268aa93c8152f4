"""Regenerate README's replay screenshot (``docs/replay_screenshot.png``) and figures.

``python diagrams/render_replay_screenshot.py [--scenario forest_demo] [--at 0.5]`` flies the
whole default flight with ``tcbf-drake fly`` into a temporary folder and screenshots its
``replay.html`` in headless Chromium (``tcbf_drake.viz.headless_screenshot``), paused at the
fraction ``--at`` of the flight (0.4: mid-flight, in the forest). Tests never write into the
checkout; this script is how the pictures are refreshed. Figure 2 and the top and side views of the
same flight are copied beside it (``docs/figure2_barriers_clearance.png``,
``docs/views_top_side.png``).
"""

import argparse
import json
import shutil
import tempfile
from pathlib import Path

from tcbf_drake.cli import main as cli
from tcbf_drake.viz import headless_screenshot


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="forest_demo")
    p.add_argument("--at", type=float, default=0.4, help="fraction of the flight (0..1)")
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
                "--out",
                str(tmp / "o"),
            ]
        )
        if code:
            return code
        png = tmp / "replay.png"
        sim_time = json.loads((tmp / "o" / "metrics.json").read_text())["filtered"]["sim_time"]
        t = args.at * sim_time
        headless_screenshot(
            tmp / "o" / "replay.html", png, tmp / "profile", size=(1280, 800), at_time=t
        )
        shutil.copy(png, args.out)
        for name in ("figure2_barriers_clearance.png", "views_top_side.png"):
            shutil.copy(tmp / "o" / name, Path(args.out).parent / name)
    print(f"wrote {args.out} (t = {t:.2f} s of {sim_time:.2f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
