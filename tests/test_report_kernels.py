"""The report's compiled passes (``analyzers/report_kernels.py``) against the numpy forms
they replace, bit for bit: the disagreement statistics, the leaders, and the seed claim's
totals without supersede (against the live table and its shares' matrices)."""

from __future__ import annotations

import numpy as np
from conftest import Fixed
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_replay_exact import agents, run_log

from analyzers.effector_stats import disagreement, disagreement_numpy, leaders, leaders_numpy
from analyzers.influence import Window, _mean, columns, log_window, tick_totals
from analyzers.seed_claim import _totals, every_totals, every_totals_apply
from analyzers.ticks import TickWeights, tick_weights
from bbs_replay import Agent, Ballot, Effector, Idle, MemorySink, hz, millis, seconds
from bbs_replay.policies.batch import SlotTable
from bbs_replay.replay import prepare
from bbs_replay.replay.prepare import COMPILED_ROWS, group_rows, group_rows_numpy, slot_table
from bbs_replay.runlog import RunLog, from_memory

VALUES = [0.0, -0.0, 1.0, -2.0, 0.5, 3.0, 1e16, -1e16, 1e-300, np.inf, -np.inf, np.nan]
PRIOS = [0.0, -0.0, 1.0, 2.5, 7.0, 50.0, 1e-300, np.nan]


def bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a).tobytes()


@st.composite
def tables(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    nb = draw(st.integers(1, 9))
    n = draw(st.integers(2, 40))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    live = rng.random((nb, n)) < draw(st.sampled_from([0.2, 0.6, 1.0]))
    pri = rng.choice(PRIOS, size=(nb, n)) * (rng.random((nb, n)) < 0.9)
    val = rng.choice(VALUES, size=(nb, n))
    if draw(st.booleans()):  # plain values besides the special ones
        val = np.where(rng.random((nb, n)) < 0.5, rng.uniform(-3, 3, (nb, n)), val)
        pri = np.where(rng.random((nb, n)) < 0.5, rng.uniform(0, 5, (nb, n)), pri)
    return live, pri, val


@settings(max_examples=300, deadline=None)
@given(tables())
def test_disagreement_kernel_is_the_numpy_form(t: tuple[np.ndarray, ...]) -> None:
    live, pri, val = t
    nb, n = live.shape
    table = SlotTable("e", [f"b{j}" for j in range(nb)], np.arange(n), val, pri,
                      np.zeros((nb, n), np.int64), live, np.zeros((nb, n), np.int64),
                      np.zeros(0, np.int64))  # fmt: skip
    with np.errstate(invalid="ignore", over="ignore"):
        want = disagreement_numpy(live, pri, val)
        got = disagreement(table)
    for w, g in zip(want, got, strict=True):
        assert w.dtype == g.dtype and bits(w) == bits(g)


@settings(max_examples=300, deadline=None)
@given(tables(), st.booleans())
def test_leaders_kernel_is_the_numpy_form(t: tuple[np.ndarray, ...], fortran: bool) -> None:
    _, pri, val = t
    w = np.abs(np.where(np.isnan(val), val, pri))  # ties, zeros, NaN
    w = np.asfortranarray(w) if fortran else w
    assert bits(leaders(w)) == bits(leaders_numpy(w))


def test_leaders_of_no_behavior() -> None:
    assert leaders(np.zeros((0, 3))).tolist() == [-1, -1, -1]


def _window(log: RunLog, frac: tuple[float, float] | None) -> Window:
    """The log's window, or the part of it between the fractions ``frac`` of its span."""
    whole = log_window(log)
    if frac is None:
        return whole
    span = whole.end_ns - whole.start_ns
    return Window(whole.start_ns + int(frac[0] * span),
                  whole.start_ns + max(1, int(frac[1] * span)))  # fmt: skip


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
@given(agents(), st.sampled_from(["consume_once", "weighted_accumulate"]),
       st.sampled_from([None, (0.2, 0.7), (0.5, 1.0), (0.0, 0.01)]))  # fmt: skip
def test_every_totals_are_the_tables_sums(
    a: tuple[Agent, int], policy: str, frac: tuple[float, float] | None
) -> None:
    log = run_log(*a)
    prep = prepare(log)
    window = _window(log, frac)
    for eff in prep.specs:
        tw = tick_weights(prep, eff, policy, outputs=False)
        sel = window.mask(tw.ticks)
        npres, share, cnt, idle = _totals(tw, sel)
        if not every_totals_apply(prep, eff, policy):
            assert len(tw.behaviors) < 2
            continue
        behaviors, sel_k, npres_k, share_sum, cnt_k, n_idle = every_totals(prep, eff, policy,
                                                                           window)
        n = max(int(np.count_nonzero(sel)), 1)
        assert behaviors == tw.behaviors and bits(sel_k) == bits(sel)
        assert npres_k.tolist() == npres.tolist() and cnt_k.tolist() == cnt.tolist()
        assert bits(share_sum / n) == bits(share)
        assert (n_idle / int(np.count_nonzero(sel)) if sel.any() else 0.0) == idle


def _aligned() -> RunLog:
    """Votes whose lifetimes end exactly at ticks (10 Hz effector, no jitter), a fast voter
    (several live votes of one behavior), zero and p_max priorities."""
    agent = Agent(p_max=50.0)
    agent.add(
        Fixed("a", hz(10), [Ballot("out", 1.0, 2.0, millis(200))]),
        Fixed("b", hz(40), [Ballot("out", -0.5, 1.0, millis(100))]),
        Fixed("c", hz(5), [Ballot("out", 3.0, 0.0, millis(300))]),
        Fixed("d", hz(2), [Ballot("out", 0.0, 50.0, millis(100))]),
        Effector("out", hz(10), lo=-10, hi=10, idle=Idle.fixed(0.0)),
    )
    sink = MemorySink()
    agent.run(seconds(5), seed=0, sinks=[sink])
    return from_memory(sink)


def test_every_totals_with_lifetimes_ending_at_ticks() -> None:
    log = _aligned()
    prep = prepare(log)
    window = log_window(log)
    for policy in ("consume_once", "weighted_accumulate"):
        tw = tick_weights(prep, "out", policy, outputs=False)
        sel = window.mask(tw.ticks)
        npres, share, cnt, idle = _totals(tw, sel)
        assert every_totals_apply(prep, "out", policy)
        _, _, npres_k, share_sum, cnt_k, n_idle = every_totals(prep, "out", policy, window)
        assert npres_k.tolist() == npres.tolist() and cnt_k.tolist() == cnt.tolist()
        assert bits(share_sum / max(int(sel.sum()), 1)) == bits(share)
        assert n_idle / int(sel.sum()) == idle


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
@given(agents(), st.sampled_from(["weighted", "consume_once", "weighted_accumulate",
                                  "priority_wta", "plain_mean"]),
       st.sampled_from([None, (0.2, 0.7), (0.0, 0.01)]))  # fmt: skip
def test_tick_totals_are_the_numpy_means(
    a: tuple[Agent, int], policy: str, frac: tuple[float, float] | None
) -> None:
    log = run_log(*a)
    prep = prepare(log)
    window = _window(log, frac)
    for eff in prep.specs:
        tw = tick_weights(prep, eff, policy)
        sel = window.mask(tw.ticks)
        tot = tick_totals(tw, sel)
        if tot is None:
            assert len(tw.behaviors) < 2 or not tw.weight.flags.f_contiguous
            continue
        n = int(sel.sum())
        cols = columns(sel)
        assert tot.ticks == n
        if n:  # rows_for's means
            assert bits(tot.live / n) == bits(_mean(tw.live[:, cols].astype(np.float64)))
            assert bits(tot.weight_sum / n) == bits(_mean(tw.weight[:, cols]))
            assert bits(tot.override / n) == bits(_mean(tw.override[:, cols].astype(float)))
            assert bits(tot.suppressed / n) == bits(_mean(tw.suppressed[:, cols].astype(float)))
        assert tot.counted.tolist() == tw.count[:, cols].sum(axis=1).tolist()
        assert tot.live.tolist() == np.count_nonzero(tw.live[:, cols], axis=1).tolist()
        # the seed claim's
        assert bits(tot.weight_sum / max(n, 1)) == bits(tw.weight[:, cols].sum(axis=1) / max(n, 1))
        idle = float((tw.count[:, cols].sum(axis=0) == 0).mean()) if sel.any() else 0.0
        assert (tot.idle / n if n else 0.0) == idle


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 6), st.integers(1, 300), st.integers(0, 2**32 - 1), st.booleans(),
       st.sampled_from([1.0, 0.5, 0.0]))  # fmt: skip
def test_tick_totals_on_any_table(nb: int, n: int, seed: int, fortran: bool, frac: float) -> None:
    """Synthetic tables (weights of any bits, either order): where :func:`tick_totals`
    answers, its sums are numpy's; it declines where numpy's order is not the tick order."""
    rng = np.random.default_rng(seed)
    w = rng.choice([0.0, 1.0, 1e16, 1e-3, 0.1, 3.0], size=(n, nb)) * rng.random((n, nb))
    weight = w.T if fortran else np.ascontiguousarray(w.T)
    live = rng.random((nb, n)) < 0.7
    count = rng.integers(0, 3, (nb, n)) * live
    tw = TickWeights("e", "p", [f"b{j}" for j in range(nb)], np.arange(n), live, count, weight,
                     rng.random((nb, n)) < 0.2, rng.random((nb, n)) < 0.2)  # fmt: skip
    sel = rng.random(n) < frac if frac < 1.0 else np.ones(n, dtype=bool)
    tot = tick_totals(tw, sel)
    if tot is None:
        return
    cols = columns(sel)
    assert bits(tot.weight_sum) == bits(tw.weight[:, cols].sum(axis=1))
    assert tot.counted.tolist() == tw.count[:, cols].sum(axis=1).tolist()
    assert tot.override.tolist() == tw.override[:, cols].sum(axis=1).tolist()
    assert tot.suppressed.tolist() == tw.suppressed[:, cols].sum(axis=1).tolist()


@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
@given(agents())
def test_slot_table_from_the_kept_rows_is_the_sorted_groups(a: tuple[Agent, int]) -> None:
    """``Prepared.slot_table`` passes the effector's rows it keeps instead of sorting the
    groups' union again: the same table."""
    prep = prepare(run_log(*a))
    for eff in prep.specs:
        got = prep.slot_table(eff)
        want = slot_table(prep.arrays, prep.groups[eff], prep.ticks[eff], eff)
        for name in ("value", "priority", "arrival", "live", "src", "seq_of_rows"):
            assert bits(getattr(got, name)) == bits(getattr(want, name)), name


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 40), st.integers(0, 2**32 - 1), st.integers(0, 3000),
       st.booleans())  # fmt: skip
def test_group_rows_compiled_is_the_stable_argsort(n_names: int, seed: int, extra: int,
                                                   skewed: bool) -> None:  # fmt: skip
    """From :data:`COMPILED_ROWS` rows ``group_rows`` is a compiled counting sort: the
    same groups, in the same order, as numpy's stable argsort (and codes out of range go
    numpy's way)."""
    rng = np.random.default_rng(seed)
    n = COMPILED_ROWS + extra
    p = rng.dirichlet(np.full(n_names, 0.2 if skewed else 5.0))
    codes = rng.choice(n_names, size=n, p=p).astype(np.int64)
    got, want = group_rows(codes, n_names), group_rows_numpy(codes, n_names)
    assert list(got) == list(want)
    for c in want:
        assert got[c].dtype == want[c].dtype and bits(got[c]) == bits(want[c])
    wide = group_rows(codes, max(1, n_names - 1))  # the last code is out of range
    assert {c: r.tolist() for c, r in wide.items()} == {
        c: r.tolist() for c, r in group_rows_numpy(codes, max(1, n_names - 1)).items()}


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 10), st.integers(0, 2**32 - 1))
def test_phi_grouped_is_the_plain_sums(nb: int, seed: int) -> None:
    """The Shapley kernel's sums four behaviors at a time (``phi_grouped``) against the form
    they replace, one behavior after the other (``phi_plain``), bit for bit."""
    import math

    from analyzers.shapley_kernel import phi_grouped, phi_plain, without_index

    rng = np.random.default_rng(seed)
    k = 1 << nb
    dist = rng.choice([0.0, 1.0, 0.5, 1e16, 1e-9, 3.0], size=k) * rng.random(k)
    weights = np.array([math.factorial(s) * math.factorial(nb - s - 1) / math.factorial(nb)
                        for s in range(nb)] + [0.0])  # fmt: skip
    size = np.array([bin(s).count("1") for s in range(k)], dtype=np.int64)
    want, got = np.zeros((nb, 3)), np.zeros((nb, 3))
    phi_plain(dist, weights, size, want, 1)
    phi_grouped(dist, weights[size], without_index(nb), got, 1)
    assert bits(got) == bits(want)
