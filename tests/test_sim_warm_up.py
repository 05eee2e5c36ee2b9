"""A real-time run's simulation is compiled before its clock starts (``sim.warm_up``)."""

from __future__ import annotations

import subprocess
import sys


def test_warm_up_leaves_every_kernel_of_the_simulation_ready() -> None:
    # in a fresh process, where nothing has used the kernels yet
    code = (
        "from bbs_replay.sim import kernels as k, load_scenario, warm_up\n"
        "used = (k.physics_step, k.sonar, k.camera, k.position, k.sonar_threat)\n"
        "assert not any(f.signatures for f in used)\n"
        "warm_up(load_scenario('default'))\n"
        "print([f.__name__ for f in used if not f.signatures])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout
