"""Take a screenshot of the Rerun viewer showing an .rrd (for docs/images/).

Runs the viewer headless (software Vulkan: Debian's ``mesa-vulkan-drivers``), moves the time
cursor with Rerun's viewer client, and saves what the viewer draws:

    apt-get install -y mesa-vulkan-drivers
    python scripts/rerun_screenshot.py bbs-demo/run.rrd docs/images/rerun-layout.png --at 90
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rrd", type=Path)
    ap.add_argument("png", type=Path)
    ap.add_argument("--at", type=float, default=-1.0, help="seconds on the time line (-1: end)")
    ap.add_argument("--port", type=int, default=9877)
    ap.add_argument("--size", default="1600x1000")
    args = ap.parse_args()
    from rerun.experimental import ViewerClient

    rerun = Path(sys.executable).parent / "rerun"
    viewer = subprocess.Popen(
        [str(rerun), "--headless", "--port", str(args.port), "--window-size", args.size,
         str(args.rrd)],
        start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        time.sleep(10)
        c = ViewerClient.connect(f"rerun+http://127.0.0.1:{args.port}/proxy")
        tl = next(t for t in c.get_state().recordings[0].timelines if t.name == "time")
        c.set_time("time", duration=tl.end / 1e9 if args.at < 0 else args.at,
                   play_state="paused")  # fmt: skip
        time.sleep(8)
        args.png.write_bytes(c.take_screenshot())
    finally:
        os.killpg(viewer.pid, signal.SIGTERM)  # the wrapper and the real viewer


if __name__ == "__main__":
    main()
