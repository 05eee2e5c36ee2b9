"""The real-time executor: the same agent on a wall clock.

Each run lasts a second or two. Rates are checked with generous tolerances (a loaded 2-core
machine), never speed: lateness figures are in benchmarks/bench_realtime.py.
"""

from __future__ import annotations

import itertools
import os
import signal
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest
from conftest import Counter, Fixed, FromFunction

from bbs_replay import Agent, Ballot, Effector, Idle, MemorySink, Reading, hz, millis, seconds
from bbs_replay.errors import ConfigError, LogError
from bbs_replay.realtime import RealTimeRunner, run_realtime
from bbs_replay.replay import compare, replay_log
from bbs_replay.runlog import RunLog, from_memory
from bbs_replay.stop import StopFlag


def wavy(t_ns: int, readings: Mapping[str, Reading | None]) -> list[Ballot]:
    r = readings["count"]
    n = r.data["n"] if r is not None else 0
    return [Ballot("speed", (n % 7) / 3 - 1.0, 2.0 + n % 3, millis(60))]


def small_agent(policy: str = "weighted", supersede: bool = True) -> Agent:
    return Agent(policy=policy, supersede=supersede).add(
        Counter("count", hz(50)),
        Fixed("cruise", hz(20), [Ballot("speed", 1.0, 1.0, millis(120))]),
        FromFunction("wavy", hz(30), wavy, sensors=["count"], latency_ns=millis(3)),
        Fixed("panic", hz(4), [Ballot("speed", -2.0, 100.0, millis(40))], phase_ns=millis(90)),
        Effector("speed", hz(40), lo=-1.5, hi=1.5, idle=Idle.fixed(0.0)),
    )


def assert_replays_exactly(log: RunLog) -> None:
    reps = replay_log(log, log.config.policy)
    assert reps
    for eff, rep in reps.items():
        live = log.outputs.filter(effector=eff)
        assert live.height > 0
        res = compare(live, rep)
        assert res["frac_changed"] == 0.0 and res["frac_mode_changed"] == 0.0, (eff, res)


def test_components_run_at_their_rates_on_epoch_timestamps() -> None:
    sink = MemorySink()
    t0 = time.time_ns()
    summary = run_realtime(small_agent(), millis(1500), sinks=[sink])
    assert not summary.interrupted
    assert sink.run is not None and sink.run.clock == "wall" and sink.run.start_ns >= t0
    expected = {"count": 50 * 1.5, "speed": 40 * 1.5}
    got = {"count": len(sink.readings), "speed": len(sink.outputs)}
    for name, n in expected.items():
        assert 0.75 * n <= got[name] <= n + 1, (name, got[name], n)
    by_behavior = {b: len([v for v in sink.votes if v.behavior == b]) for b in ("cruise", "wavy")}
    assert 0.75 * 30 <= by_behavior["cruise"] <= 31
    assert 0.75 * 45 <= by_behavior["wavy"] <= 46
    ticks = [o.t_ns for o in sink.outputs]
    assert ticks == sorted(ticks) and ticks[0] >= t0
    gaps = sorted(b - a for a, b in itertools.pairwise(ticks))
    assert abs(gaps[len(gaps) // 2] - hz(40)) < millis(5)  # median tick period
    # the records the core makes are strictly ordered in time, votes included
    arrivals = [v.arrival_ns for v in sink.votes]
    assert arrivals == sorted(arrivals) and len(set(arrivals)) == len(arrivals)
    assert all(v.arrival_ns >= v.cast_ns + (millis(3) if v.behavior == "wavy" else 0)
               for v in sink.votes)  # fmt: skip


@pytest.mark.parametrize(
    ("policy", "supersede"),
    [("weighted", True), ("weighted", False), ("consume_once", True), ("wta_incumbent", True)],
)
def test_a_real_time_run_replays_bit_exact_under_its_own_policy(
    policy: str, supersede: bool
) -> None:
    sink = MemorySink()
    run_realtime(small_agent(policy, supersede), millis(1200), sinks=[sink])
    assert_replays_exactly(from_memory(sink))


def test_a_hanging_and_a_raising_behavior_do_not_stop_the_others() -> None:
    release = threading.Event()

    def hang(t_ns: int, readings: Any) -> None:
        release.wait(30)

    def boom(t_ns: int, readings: Any) -> None:
        raise RuntimeError("sensor cable cut")

    agent = small_agent().add(
        FromFunction("stuck", hz(10), hang), FromFunction("broken", hz(10), boom)
    )
    sink = MemorySink()
    start = time.monotonic()
    try:
        summary = run_realtime(agent, millis(1500), sinks=[sink])
    finally:
        release.set()
    assert time.monotonic() - start < 10  # it ended although "stuck" never returned
    end = summary.end_ns
    recent = [v for v in sink.votes if v.behavior == "cruise" and v.arrival_ns > end - millis(400)]
    assert recent  # cruise kept voting to the end
    assert len(sink.outputs) >= 0.75 * 60
    kinds = {(e.kind, e.component) for e in sink.events}
    assert ("fault", "broken") in kinds and ("disabled", "broken") in kinds
    assert ("deadline_miss", "stuck") in kinds
    assert ("fault", "stuck") in kinds  # abandoned at the end, and said so
    assert summary.deadline_misses["stuck"] >= 5
    assert summary.faults["broken"] == 1
    assert_replays_exactly(from_memory(sink))


def test_a_restarting_behavior_restarts_and_a_raising_effector_apply_is_a_fault() -> None:
    calls = {"n": 0}

    def flaky(t_ns: int, readings: Any) -> list[Ballot]:
        calls["n"] += 1
        if calls["n"] % 5 == 0:
            raise ValueError("glitch")
        return [Ballot("speed", 0.5, 1.0, millis(100))]

    def bad_driver(out: Any) -> None:
        raise OSError("bus error")

    agent = Agent().add(
        FromFunction("flaky", hz(20), flaky, on_fault="restart", max_restarts=2),
        Effector("speed", hz(20), on_output=bad_driver),
    )
    sink = MemorySink()
    summary = run_realtime(agent, millis(1500), sinks=[sink])
    kinds = [(e.kind, e.component) for e in sink.events]
    assert kinds.count(("restarted", "flaky")) == 2
    assert ("disabled", "flaky") in kinds
    assert summary.faults["speed"] >= 10  # every apply raised; the ticks went on
    assert len(sink.outputs) >= 0.75 * 30


def test_stop_from_another_thread_ends_the_run_as_interrupted() -> None:
    flag = StopFlag()
    runner = RealTimeRunner(small_agent(), stop=flag)
    threading.Timer(0.5, runner.stop).start()
    sink = MemorySink()
    runner.sinks.append(sink)
    summary = runner.run(None)  # until stopped
    assert summary.interrupted and sink.summary is summary
    assert sink.events[-1].kind == "finished"
    assert len(sink.outputs) > 5


@pytest.mark.skipif(not hasattr(signal, "SIGTERM") or os.name != "posix", reason="POSIX signals")
def test_a_signal_whose_handler_outlasts_the_cores_wait_still_stops_the_run() -> None:
    # The core idles in a timed wait on its results queue; a handler that runs there and
    # ends after the wait's deadline once left the wait blocked for good (CPython's
    # SimpleQueue), so the flag it set was never seen: SIGTERM hung `bbs record --realtime`.
    flag = StopFlag()
    agent = Agent().add(
        Fixed("slow", hz(2), [Ballot("speed", 1.0, 1.0, millis(900))]),
        Effector("speed", hz(2), lo=-1.5, hi=1.5, idle=Idle.fixed(0.0)),
    )
    runner = RealTimeRunner(agent, stop=flag)

    def slow_handler(signum: int, frame: Any) -> None:
        t = time.monotonic()
        while time.monotonic() - t < 0.12:  # longer than any wait of the core (50 ms)
            pass
        flag.set(signum)

    def rescue() -> None:  # wakes a wait that would never end, so the test fails, not hangs
        if not done.wait(10):
            runner._results.put((None, ("slow", True), None))
            runner.stop()

    done = threading.Event()
    old = signal.signal(signal.SIGTERM, slow_handler)
    try:
        threading.Timer(0.6, os.kill, (os.getpid(), signal.SIGTERM)).start()
        threading.Thread(target=rescue, daemon=True).start()
        t0 = time.monotonic()
        summary = runner.run(None)
        elapsed = time.monotonic() - t0
    finally:
        done.set()
        signal.signal(signal.SIGTERM, old)
    assert summary.interrupted and flag.signum == signal.SIGTERM
    assert elapsed < 5, f"the run went on {elapsed:.1f} s after the signal"


def test_controls_enable_and_disable_behaviors_in_real_time() -> None:
    agent = small_agent()
    sink = MemorySink()
    runner = RealTimeRunner(agent, sinks=[sink], schedule=[(millis(300), "disable", "cruise")])
    threading.Timer(0.7, runner.enable, args=("cruise",)).start()
    runner.run(millis(1200))
    ev = [(e.kind, e.component) for e in sink.events if e.component == "cruise"]
    assert ev == [("disabled", "cruise"), ("enabled", "cruise")]
    with pytest.raises(ConfigError, match="no behavior"):
        runner.enable("nobody")


def test_a_world_is_stepped_in_real_time_and_sampled_under_its_lock() -> None:
    class Clock:
        def __init__(self) -> None:
            self.steps: list[int] = []

        def reset(self, seed: int) -> None:
            self.steps = []

        def step(self, t_ns: int, dt_ns: int) -> None:
            self.steps.append(t_ns)

        def snapshot(self, t_ns: int) -> dict[str, Any]:
            return {"boat": {"x": float(len(self.steps))}}

        def metrics(self) -> dict[str, Any]:
            return {"steps": len(self.steps)}

    world = Clock()
    sink = MemorySink()
    summary = run_realtime(
        small_agent(), millis(1000), sinks=[sink], world=world, physics_period_ns=millis(20)
    )
    assert 0.75 * 50 <= summary.mission["steps"] <= 52
    assert len(sink.worlds) == summary.mission["steps"]


def test_bad_arguments_are_refused() -> None:
    with pytest.raises(ConfigError, match="duration_ns"):
        run_realtime(small_agent(), 0)
    with pytest.raises(ConfigError, match="no effector"):
        run_realtime(Agent(), millis(10))
    runner = RealTimeRunner(small_agent())
    runner.run(millis(50))
    with pytest.raises(ConfigError, match="runs once"):
        runner.run(millis(50))


def test_the_threaded_recorder_writes_a_whole_log_that_replays_exactly(tmp_path: Path) -> None:
    from recorders.reader import load
    from recorders.threaded import ThreadedRecorder

    path = tmp_path / "rt.mcap"
    rec = ThreadedRecorder(path, flush_interval_s=0.2)
    summary = run_realtime(small_agent(), millis(1500), sinks=[rec])
    log = load(path)
    assert not log.recovered and log.recovery_note == ""
    assert log.config.clock == "wall" and summary.dropped == {}
    assert log.votes.height == summary.votes and log.outputs.height == summary.outputs
    assert rec.flushes >= 3
    assert_replays_exactly(log)


def test_the_threaded_recorder_flushes_chunks_during_silence(tmp_path: Path) -> None:
    from bbs_replay import EffectorOutput, Mode, RunInfo, RunSummary
    from recorders.reader import load
    from recorders.threaded import ThreadedRecorder

    path = tmp_path / "quiet.mcap"
    rec = ThreadedRecorder(path, flush_interval_s=0.05)
    agent = Agent().add(Effector("speed", hz(10)))
    info = RunInfo("test", "weighted", 100.0, True, 0, seconds(10), agent.describe(),
                   clock="wall", start_ns=1)  # fmt: skip
    rec.start(info)
    for i in range(3):
        rec.output(EffectorOutput("speed", 1 + i, 0.5, Mode.FUSED, 1, None, False))
    deadline = time.monotonic() + 10
    while True:  # no more messages come: the timer alone must put these three on disk
        time.sleep(0.05)
        partial = tmp_path / "copy.mcap"
        partial.write_bytes(path.read_bytes())
        try:
            log = load(partial)
        except LogError:  # not even the metadata on disk yet
            assert time.monotonic() < deadline
            continue
        if log.outputs.height == 3 or time.monotonic() > deadline:
            break
    assert log.recovered and log.outputs.height == 3
    rec.finish(RunSummary(end_ns=10, outputs=3))
    assert not load(path).recovered


def test_the_threaded_recorder_counts_and_logs_what_it_drops(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from bbs_replay import EffectorOutput, Mode, RunInfo, RunSummary
    from bbs_replay.cli import main
    from recorders.reader import load
    from recorders.threaded import ThreadedRecorder

    path = tmp_path / "drops.mcap"
    rec = ThreadedRecorder(path, queue_size=10)
    agent = Agent().add(Effector("speed", hz(10)))
    info = RunInfo("test", "weighted", 100.0, True, 0, seconds(10), agent.describe(),
                   clock="wall", start_ns=0)  # fmt: skip
    rec.start(info)
    n = 20_000
    for i in range(n):  # far faster than any disk: the queue fills
        rec.output(EffectorOutput("speed", i, 0.5, Mode.FUSED, 1, None, False))
    summary = RunSummary(end_ns=n, outputs=n)
    rec.finish(summary)
    dropped = summary.dropped["outputs"]
    assert dropped > 0 and rec.dropped["outputs"] == dropped
    log = load(path)
    assert log.outputs.height == n - dropped
    ev = log.events.filter(kind="dropped")
    assert ev.height >= 1 and ev["component"][0] == "recorder"
    assert f"{dropped} in all" in ev["detail"][-1]
    out = CliRunner().invoke(main, ["info", str(path)]).output
    assert f"dropped by the recorder: {dropped:,} (outputs {dropped:,})" in out
