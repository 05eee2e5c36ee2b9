"""A checker users run on their own policy, as Gymnasium ships ``check_env``.

:func:`check_policy` calls a policy on generated live sets (seeded, so a report is
reproducible) and says which of the fusion laws hold, with the first counterexample of each
that does not. The laws:

- ``answers``: it never raises and always gives a valid answer (a finite value, a mode, a
  value with every mode but ``IDLE``);
- ``deterministic``: the same live set (and a fresh ``ctx.state``) gives the same bits;
- ``idle_when_empty``: with nothing live, the answer is ``IDLE``;
- ``bounded``: a value lies within the range of the live votes' values;
- ``bounded_by_counted``: a value lies within the range of the votes Equation 1 counts (the
  positive-priority ones, or all when none is positive);
- ``override``: when a live vote has ``p_max``, the answer is the latest such vote's value
  (the seed's first special case);
- ``zero_priority_only_alone``: adding a zero-priority vote to a live set that has a
  positive one changes nothing (the seed's second special case).

The first four are laws of any fusion; the last three are the seed's rules, which a policy
may deliberately not follow (``plain_mean`` ignores priorities).
"""

from __future__ import annotations

import math
import random
import struct
from dataclasses import dataclass

from ..errors import PolicyError
from ..fusion import FuseContext, Fusion, top_vote
from ..records import Mode
from ..vote import Vote
from .base import Policy

P_MAX = 100.0
LAWS = ("answers", "deterministic", "idle_when_empty", "bounded", "bounded_by_counted",
        "override", "zero_priority_only_alone")  # fmt: skip
#: the laws of any fusion; the others are the seed's rules
CORE_LAWS = ("answers", "deterministic", "idle_when_empty", "bounded")


@dataclass
class LawResult:
    """One law: whether it held on every generated case, how many cases it applied to, and
    the first counterexample (the live set and what the policy answered) if not."""

    law: str
    holds: bool
    cases: int
    counterexample: str | None = None


def _bits(x: float | None) -> int | None:
    return None if x is None else struct.unpack("<q", struct.pack("<d", x))[0]


def _live_set(rng: random.Random, supersede: bool) -> list[Vote]:
    n = rng.choice([0, 1, 1, 2, 2, 3, 3, 4, 5, 6])
    values = [0.0, -0.0, 1.0, -1.0, 2.5, 1e-3, -7.25, 100.0]
    votes = []
    for k in range(n):
        b = f"b{k}" if supersede else f"b{rng.randrange(3)}"
        x = rng.choice(values) if rng.random() < 0.4 else round(rng.uniform(-10, 10), 3)
        p = rng.choice([0.0, 0.0, 1.0, 2.5, 10.0, P_MAX, round(rng.uniform(0, P_MAX), 2)])
        arrival = rng.randrange(0, 1_000_000_000, 1_000_000)
        life = rng.choice([50, 100, 300, 1000]) * 1_000_000
        votes.append(Vote(b, "e", x, p, life, arrival, arrival, k))
    votes.sort(key=lambda v: (v.behavior, v.arrival_ns, v.seq))
    return votes


def _show(live: list[Vote], out: object) -> str:
    vs = ", ".join(f"{v.behavior}(x={v.value:g}, p={v.priority:g}, arrival={v.arrival_ns})"
                   for v in live)  # fmt: skip
    return f"live [{vs}] -> {out}"


def check_policy(policy: Policy, *, cases: int = 500, seed: int = 0) -> list[LawResult]:
    """The laws of the module docstring, checked on ``cases`` generated live sets."""
    rng = random.Random(seed)
    results = {law: LawResult(law, True, 0) for law in LAWS}

    def fail(law: str, live: list[Vote], out: object) -> None:
        r = results[law]
        if r.holds:
            r.holds, r.counterexample = False, _show(live, out)

    def answer(live: list[Vote]) -> Fusion | str:
        ctx = FuseContext(1_000_000_000, P_MAX, "e", -math.inf, math.inf)
        try:
            return policy.run(live, ctx)
        except PolicyError as err:
            return str(err)
        except KeyboardInterrupt:
            raise
        except BaseException as err:  # SystemExit and the like: the policy's fault
            return f"{type(err).__name__}: {err}"

    for i in range(cases):
        live = _live_set(rng, supersede=i % 2 == 0)
        out = answer(live)
        results["answers"].cases += 1
        if isinstance(out, str) or not isinstance(out.mode, Mode):
            fail("answers", live, out)
            continue
        again = answer(list(live))
        results["deterministic"].cases += 1
        if isinstance(again, str) or (_bits(again.value), again.mode, again.winner) != (
            _bits(out.value), out.mode, out.winner):  # fmt: skip
            fail("deterministic", live, f"{out} then {again}")
        if not live:
            results["idle_when_empty"].cases += 1
            if out.mode is not Mode.IDLE or out.value is not None:
                fail("idle_when_empty", live, out)
            continue
        if out.value is not None:
            xs = [v.value for v in live]
            results["bounded"].cases += 1
            if not min(xs) <= out.value <= max(xs):
                fail("bounded", live, out)
            pos = [v.value for v in live if v.priority > 0.0] or xs
            if top_vote(live, P_MAX) is None:
                results["bounded_by_counted"].cases += 1
                if not min(pos) <= out.value <= max(pos):
                    fail("bounded_by_counted", live, out)
        top = top_vote(live, P_MAX)
        if top is not None:
            results["override"].cases += 1
            if _bits(out.value) != _bits(top.value) or out.mode is not Mode.OVERRIDE:
                fail("override", live, f"{out} (expected the override {top.value:g})")
        if any(v.priority > 0.0 for v in live) and len(live) < 6:
            extra = Vote("zz_zero", "e", rng.uniform(-50, 50), 0.0, 10**9, 0, 0, 99)
            with_zero = sorted([*live, extra], key=lambda v: (v.behavior, v.arrival_ns, v.seq))
            got = answer(with_zero)
            results["zero_priority_only_alone"].cases += 1
            if isinstance(got, str) or _bits(got.value) != _bits(out.value):
                fail("zero_priority_only_alone", with_zero, f"{got} (without it: {out.value})")
    return [results[law] for law in LAWS]
