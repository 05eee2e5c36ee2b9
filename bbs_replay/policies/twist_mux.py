"""``twist_mux``: the ROS velocity multiplexer's arbitration, point by point.

Modelled on ``ros-teleop/twist_mux`` (``topic_handle.hpp``, ``twist_mux.cpp``, ROS 2 4.x):

- an input is **masked** when it has timed out or when a lock of *higher* priority is
  engaged (``isMasked``: ``hasExpired() || priority < lock_priority``);
- the output is the highest-priority input that is not masked; ties go to the first in the
  mux's configuration order (``hasPriority`` keeps the first strict maximum); an input of
  priority 0 never wins (the maximum starts at 0);
- an input times out when ``timeout > 0`` and ``(now - stamp) > timeout``, computed in
  double-precision seconds as twist_mux does: it is still live at exactly its timeout, and a
  timeout of 0 (or less) never expires. Before its first message an input's stamp is time 0;
- a lock is engaged when its last ``std_msgs/Bool`` said ``true`` or when it has timed out
  (a *heartbeat* lock: engaged while its publisher is silent, also before its first message
  when its timeout is > 0); the lock priority is the highest engaged one (0 if none);
- the mux publishes only when an input's message arrives and that input then has priority:
  at an arrival tick (``ctx.trigger`` set: an event-driven effector) the winner's own vote
  must have arrived at this very instant, else the answer is idle (nothing published). So a
  lower input that regains priority when a higher one times out is published again only on
  its own next message. (Several messages arriving at the same nanosecond make one tick;
  the winner is decided after all of them.) At a periodic tick the answer is the winner's
  latest message: what the mux would forward at that instant.

Configuration (``FuseContext.config``, the log's ``policy_config["twist_mux"]``, written by
``bbs import``): ``inputs``, in the mux's configuration order, each ``behavior``,
``priority`` (0-255), ``timeout_ns``; ``locks``, each ``sensor`` (the sensor whose readings
hold the lock's messages, field ``data``), ``priority``, ``timeout_ns``. The votes carry the
priorities and, as lifetimes, the timeouts (``bbs import`` sets each lifetime to the first
nanosecond at which twist_mux's own test says expired), so what-if changes to priorities or
lifetimes apply. Without a configuration the policy is a winner-takes-all over the live votes
with twist_mux's tie and zero-priority rules (ties by ``ranks``, then by name).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from ..fusion import FuseContext, Fusion
from ..records import Mode
from ..vote import Vote
from .attribution import WINNER
from .base import Policy
from .registry import register


def mux_expired(now_ns: int, stamp_ns: int, timeout_ns: int) -> bool:
    """twist_mux's ``hasExpired``: ``timeout > 0 && (now.seconds() - stamp.seconds()) >
    timeout.seconds()``, each time converted to double seconds as rclcpp does
    (``double(ns) / 1e9``)."""
    if timeout_ns <= 0:
        return False
    return (float(now_ns) / 1e9 - float(stamp_ns) / 1e9) > float(timeout_ns) / 1e9


def mux_lifetime_ns(arrival_ns: int, timeout_ns: int, never_ns: int) -> int:
    """The lifetime that makes the half-open live rule (``t < arrival + lifetime``) agree
    with :func:`mux_expired` for a message stamped ``arrival_ns``: the first nanosecond at
    which twist_mux says expired, minus the arrival (``timeout_ns + 1`` when no rounding is
    involved); ``never_ns`` for a timeout that never expires."""
    if timeout_ns <= 0:
        return never_ns
    lo, hi = arrival_ns + timeout_ns - 4096, arrival_ns + timeout_ns + 4096
    while mux_expired(lo, arrival_ns, timeout_ns):
        lo -= 4096
    while not mux_expired(hi, arrival_ns, timeout_ns):
        hi += 4096
    while hi - lo > 1:  # invariant: lo not expired, hi expired
        mid = (lo + hi) // 2
        if mux_expired(mid, arrival_ns, timeout_ns):
            hi = mid
        else:
            lo = mid
    return max(1, hi - arrival_ns)


def lock_priority(ctx: FuseContext, locks: Sequence[Mapping[str, Any]]) -> int:
    """``getLockPriority``: the highest priority among the engaged locks, 0 if none."""
    out = 0
    for lk in locks:
        r = ctx.readings.get(str(lk["sensor"]))
        stamp = r.t_ns if r is not None else 0
        data = bool(r.data.get("data", False)) if r is not None else False
        if (mux_expired(ctx.t_ns, stamp, int(lk["timeout_ns"])) or data) and out < lk["priority"]:
            out = int(lk["priority"])
    return out


def mux_winner(live: Sequence[Vote], ctx: FuseContext) -> tuple[str | None, Vote | None]:
    """``hasPriority``'s choice at ``ctx.t_ns``: the input that has priority (or ``None``)
    and its latest live vote (``None`` for an input that has priority without a message,
    e.g. a never-expiring one that never published)."""
    config = ctx.config
    inputs: Sequence[Mapping[str, Any]] = config.get("inputs", ())
    lock_p = lock_priority(ctx, config.get("locks", ()))
    latest: dict[str, Vote] = {}
    for v in live:
        held = latest.get(v.behavior)
        if held is None or (v.arrival_ns, v.seq) > (held.arrival_ns, held.seq):
            latest[v.behavior] = v
    configured = {str(i["behavior"]): i for i in inputs}
    others = sorted((b for b in latest if b not in configured),
                    key=lambda b: (ctx.ranks.get(b, 2**62), b))  # fmt: skip
    best, winner = 0.0, None
    for name in [*configured, *others]:
        held = latest.get(name)
        if held is not None:
            prio = held.priority  # live: not timed out (its lifetime is twist_mux's timeout)
        else:  # no live message: timed out, or never received (stamp 0)
            cfg = configured.get(name)
            if cfg is None or mux_expired(ctx.t_ns, 0, int(cfg["timeout_ns"])):
                continue
            prio = float(cfg["priority"])
        if prio < lock_p:
            continue
        if best < prio:
            best, winner = prio, name
    return winner, latest.get(winner) if winner is not None else None


def twist_mux(live: Sequence[Vote], ctx: FuseContext) -> Fusion:
    """twist_mux's arbitration (module docstring): the unmasked input of highest priority,
    ties by configuration order, never priority 0; at an arrival-triggered tick only the
    winner's own arrival is published (idle otherwise)."""
    winner, vote = mux_winner(live, ctx)
    if winner is None or vote is None:
        return Fusion(None, Mode.IDLE)
    if ctx.trigger is not None and vote.arrival_ns != ctx.t_ns:
        return Fusion(None, Mode.IDLE)  # what arrived now is not the input that has priority
    mode = Mode.OVERRIDE if vote.priority == ctx.p_max else Mode.FUSED
    return Fusion(vote.value, mode, winner)


TWIST_MUX = register(
    Policy(
        "twist_mux",
        twist_mux,
        "ROS twist_mux: highest unmasked priority, config-order ties, locks",
        attribution=WINNER,
    )
)
