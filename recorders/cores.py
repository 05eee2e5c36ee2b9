"""The cores this process may use: its CPU affinity and its cgroup's CPU quota. Read by
``bbs record``'s choice of a writer process (``process.a_core_is_free``) and by the reader's
decode on two threads (``wirekernel.decode_batch``)."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path


def usable_cores() -> int:
    """The cores this process may run on: its CPU affinity, and no more than its cgroup's
    CPU quota allows (a container's ``--cpus``, a Kubernetes limit), rounded down."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        cores = os.cpu_count() or 1
    quota = cgroup_cpu_quota()
    if quota is not None:
        cores = min(cores, max(1, int(quota)))
    return cores


def cgroup_cpu_quota(
    root: Path = Path("/sys/fs/cgroup"), membership: Path = Path("/proc/self/cgroup")
) -> float | None:
    """The CPU quota of this process's cgroup and its ancestors, in cores (cgroup v2's
    ``cpu.max``, v1's ``cpu.cfs_quota_us`` / ``cpu.cfs_period_us``); ``None`` if none is
    set or none can be read."""
    try:
        lines = membership.read_text().splitlines()
    except OSError:
        return None
    quotas: list[float] = []
    for line in lines:
        parts = line.split(":", 2)
        if len(parts) != 3:
            continue
        _, controllers, rel = parts
        if controllers == "":  # v2: one hierarchy
            base = root
        elif "cpu" in controllers.split(","):
            base = root / controllers
            if not base.is_dir():
                base = root / "cpu"
        else:
            continue
        here = base / rel.lstrip("/")
        for d in (here, *here.parents):  # a limit on any ancestor applies too
            if not d.is_relative_to(base):
                break
            with contextlib.suppress(OSError, ValueError, ZeroDivisionError):
                if controllers == "":
                    q, period = (d / "cpu.max").read_text().split()[:2]
                    if q != "max":
                        quotas.append(int(q) / int(period))
                else:
                    q = (d / "cpu.cfs_quota_us").read_text().strip()
                    if int(q) > 0:
                        period = (d / "cpu.cfs_period_us").read_text().strip()
                        quotas.append(int(q) / int(period))
    return min(quotas) if quotas else None
