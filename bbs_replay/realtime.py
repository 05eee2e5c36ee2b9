"""The real-time executor: the same :class:`~bbs_replay.agent.Agent` against a wall clock.

    from bbs_replay.realtime import run_realtime
    summary = run_realtime(agent, seconds(10), sinks=[ThreadedRecorder("run.mcap")])

**Threads, not asyncio.** A component is ordinary synchronous code (``Sensor.sample``,
``Behavior.step``, ``Effector.apply``) that may call a driver, a library or a model that
blocks. Under asyncio one such call stops the event loop and every other component with it;
here each component runs on its own worker thread, so a behavior that hangs stops only
itself. A stuck thread cannot be killed in Python, but it is abandoned: the run goes on, its
missed activations are logged, and at the end it is reported and left behind (workers are
daemon threads).

**One core thread** (the caller's) owns the run's state, exactly as the discrete-event loop
does: it keeps the schedule on a monotonic clock, dispatches activations to the workers,
takes their results, validates ballots, delivers votes, fuses at effector ticks and calls the
sinks, through the same :class:`~bbs_replay.agent.RunState` methods as a simulated run. Every
time it records is read from one monotonic clock mapped to Unix-epoch nanoseconds at the
start, and made strictly increasing; a vote's ``arrival_ns`` is the moment the core put it in
its effector's live set and a tick's ``t_ns`` the moment the core fused. So a vote that
counted in a tick arrived before it and one that did not arrived after it, the liveness rule
of design §2 evaluated on the logged times gives the live sets the effector used, and the log
replays bit-exact under its own policy like a simulated one.

**Deadlines.** Activation ``n`` of a component is due at ``t0 + phase_ns + n * period_ns``
(``t0``: when the sinks have started and the workers run, a few ms after ``start_ns``)
(``jitter_ns`` is ignored: the clock brings its own). A sensor or behavior still busy with its
previous activation misses the next one (skipped); an effector tick that fires more than
``late_tolerance * period_ns`` after it was due is late; an effector whose ``apply`` is still
busy gets only the newest output when it is free. Each miss is counted in
``RunSummary.deadline_misses`` and reported as a ``deadline_miss`` event, at most one per
component and second (with the count and the worst lateness since the previous report), so a
hung or overloaded component cannot flood the log.
"""

from __future__ import annotations

import heapq
import queue
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from .agent import Agent, RunState, World
from .components import Behavior, Component, Effector, Sensor
from .errors import ConfigError
from .records import EffectorOutput, EventKind, Reading
from .sinks import RunSummary, Sink
from .stop import StopFlag

_CONTROL, _WORLD, _SENSOR, _BEHAVIOR, _ARRIVAL, _EFFECTOR = range(6)
_MAX_WAIT_NS = 50_000_000  # the core wakes at least this often to see a stop request
_REPORT_NS = 1_000_000_000  # at most one deadline_miss event per component and second
_KEEP = 100_000  # lateness samples kept per component


@dataclass
class _Misses:
    """Deadline misses of one component not yet reported in an event."""

    count: int = 0
    worst_ns: int = 0
    what: str = ""
    last_report_ns: int = -(2**62)


@dataclass
class Lateness:
    """How late each component's activations started (ns after they were due), newest
    ``_KEEP`` per component: for benchmarks and tests."""

    by_component: dict[str, deque[int]] = field(default_factory=dict)

    def add(self, name: str, late_ns: int) -> None:
        d = self.by_component.get(name)
        if d is None:
            d = self.by_component[name] = deque(maxlen=_KEEP)
        d.append(late_ns)


class _Worker:
    """One component's thread: runs one job at a time and posts its result to the core."""

    def __init__(self, comp: Component, results: queue.Queue[Any]) -> None:
        self.comp = comp
        self.results = results
        self.inbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self.busy = False
        self.job_t = 0  # the activation time of the job in progress
        self.job_kind = 0
        self.skipped = 0  # activations missed while this job runs
        self.pending: EffectorOutput | None = None  # an effector's newest unapplied output
        self.thread = threading.Thread(target=self._loop, name=f"bbs-{comp.name}", daemon=True)

    def submit(self, kind: int, t: int, fn: Callable[[], Any]) -> None:
        self.busy = True
        self.job_kind = kind
        self.job_t = t
        self.skipped = 0
        self.inbox.put(fn)

    def _loop(self) -> None:
        while True:
            fn = self.inbox.get()
            if fn is None:
                return
            try:
                res, err = fn(), None
            except BaseException as e:  # a component's failure is the core's to report
                res, err = None, e
            self.results.put((self, res, err))


class RealTimeRunner:
    """Runs one agent in real time; see the module's documentation.

    ``sinks`` receive the same calls as in a simulated run (from the core thread only); use a
    non-blocking sink such as ``recorders.threaded.ThreadedRecorder`` so that components never
    wait on a disk. ``world`` (optional) is stepped by the core every ``physics_period_ns``
    with the real elapsed time, and sensors sample it under a lock so that they never see a
    half-made step. ``schedule`` holds ``(t_ns from start, "enable" | "disable", behavior)``.
    :meth:`stop`, :meth:`enable` and :meth:`disable` may be called from any thread.
    ``late_tolerance``: an effector tick more than this fraction of its period late is a
    deadline miss. ``switch_interval_s``: the interpreter's thread switch interval during the
    run (``sys.setswitchinterval``; Python's 5 ms default lets one busy thread delay a tick by
    that much). ``progress(t_ns from start)`` is called on the core thread about every 0.1 s.
    """

    def __init__(
        self,
        agent: Agent,
        *,
        sinks: Iterable[Sink] = (),
        world: World | None = None,
        physics_period_ns: int = 10_000_000,
        seed: int = 0,
        scenario: str = "",
        schedule: Iterable[tuple[int, str, str]] = (),
        stop: StopFlag | None = None,
        late_tolerance: float = 0.1,
        switch_interval_s: float | None = 0.001,
        progress: Callable[[int], None] | None = None,
    ) -> None:
        agent.check()
        event_driven = [e.name for e in agent.effectors.values() if e.event_driven]
        if event_driven:
            raise ConfigError(
                f"effector {event_driven[0]!r} is event-driven (no period): real-time runs "
                "need periodic effectors; event-driven ones run in simulation (Agent.run)"
            )
        if not (isinstance(physics_period_ns, int) and physics_period_ns > 0):
            raise ConfigError(f"physics_period_ns must be an int > 0, got {physics_period_ns!r}")
        if not late_tolerance >= 0:
            raise ConfigError(f"late_tolerance must be >= 0, got {late_tolerance!r}")
        self.agent = agent
        self.sinks = list(sinks)
        self.world = world
        self.physics_period_ns = physics_period_ns
        self.seed = seed
        self.scenario = scenario
        self.schedule = list(schedule)
        for t, action, name in self.schedule:
            if action not in ("enable", "disable") or name not in agent.behaviors:
                raise ConfigError(f"bad schedule entry {(t, action, name)!r}")
        self.flag = stop if stop is not None else StopFlag()
        self.late_tolerance = late_tolerance
        self.switch_interval_s = switch_interval_s
        self.progress = progress
        self.lateness = Lateness()
        # a Queue, not a SimpleQueue, for the core's timed wait: in CPython 3.11 a signal
        # handler that runs inside SimpleQueue.get(timeout=...) and ends past the deadline
        # leaves the wait blocked for good (the remaining timeout turns negative, which means
        # "forever"), so a SIGTERM while the core idled could hang a run (about one real-time
        # `bbs record` in twenty on a busy machine). Queue.get waits on a lock whose timed
        # acquire treats a deadline passed during a handler as a timeout.
        self._results: queue.Queue[Any] = queue.Queue()
        self._ran = False

    # -- from any thread
    def stop(self) -> None:
        """End the run at the next event, as interrupted."""
        self.flag.set(0)

    def enable(self, name: str) -> None:
        self._control(name, True)

    def disable(self, name: str) -> None:
        self._control(name, False)

    def _control(self, name: str, on: bool) -> None:
        if name not in self.agent.behaviors:
            raise ConfigError(f"no behavior named {name!r}")
        self._results.put((None, (name, on), None))

    # -- the run
    def run(self, duration_ns: int | None = None) -> RunSummary:
        """Run for ``duration_ns`` (``None``: until :meth:`stop`, a stop signal, or the
        world's ``done()``) and return the summary."""
        if duration_ns is not None and (
            isinstance(duration_ns, bool) or not isinstance(duration_ns, int) or duration_ns <= 0
        ):
            raise ConfigError(f"duration_ns must be an int > 0 or None, got {duration_ns!r}")
        if self._ran:
            raise ConfigError("a RealTimeRunner runs once; make a new one for the next run")
        self._ran = True
        old_switch = sys.getswitchinterval()
        if self.switch_interval_s is not None:
            sys.setswitchinterval(self.switch_interval_s)
        try:
            return _Core(self, duration_ns).run()
        finally:
            sys.setswitchinterval(old_switch)


def run_realtime(
    agent: Agent,
    duration_ns: int | None = None,
    *,
    sinks: Iterable[Sink] = (),
    world: World | None = None,
    physics_period_ns: int = 10_000_000,
    seed: int = 0,
    scenario: str = "",
    stop: StopFlag | None = None,
) -> RunSummary:
    """Run ``agent`` in real time for ``duration_ns`` (``None``: until stopped); see
    :class:`RealTimeRunner`."""
    return RealTimeRunner(
        agent, sinks=sinks, world=world, physics_period_ns=physics_period_ns, seed=seed,
        scenario=scenario, stop=stop,
    ).run(duration_ns)  # fmt: skip


class _Core:
    """The core thread's loop for one run."""

    def __init__(self, runner: RealTimeRunner, duration_ns: int | None) -> None:
        self.r = runner
        agent = runner.agent
        self.state = RunState(
            agent, runner.seed, runner.sinks, runner.world, runner.physics_period_ns,
            "wall", runner.scenario, duration_ns or 0,
        )  # fmt: skip
        self.mono0 = time.monotonic_ns()
        self.base = self.state.base
        self.end_ns = self.base + duration_ns if duration_ns is not None else 2**62
        self.last = self.base - 1
        self.sched0 = self.base  # the schedule's origin: set once the workers run
        self.results = runner._results
        self.heap: list[tuple[int, int, int, int, Any]] = []
        self.counter = 0
        self.world_lock = threading.Lock() if runner.world is not None else None
        self.workers: dict[str, _Worker] = {}
        self.last_value: dict[str, float | None] = dict.fromkeys(agent.effectors)
        self.misses: dict[str, _Misses] = {}
        self.sensors = list(agent.sensors.values())
        self.behaviors = list(agent.behaviors.values())
        self.effectors = list(agent.effectors.values())
        self.snapshot: Callable[[int], Any] | None = None

    # -- time
    def clock(self) -> int:
        return self.base + time.monotonic_ns() - self.mono0

    def stamp(self) -> int:
        """Now, strictly after every earlier stamp: the time of the core's next record."""
        t = self.clock()
        if t <= self.last:
            t = self.last + 1
        self.last = t
        self.state.now = t
        return t

    def push(self, t: int, cls: int, key: int, payload: Any) -> None:
        self.counter += 1
        heapq.heappush(self.heap, (t, cls, key, self.counter, payload))

    def due(self, c: Component, n: int) -> int:
        return self.sched0 + c.phase_ns + n * c.period_ns

    def push_next(self, c: Component, cls: int, key: int, n: int, now: int) -> None:
        """Schedule activation ``n``, or the first one still ahead if ``n`` is already past
        (each activation passed over is a missed deadline)."""
        t = self.due(c, n)
        if t <= now:
            m = (now - self.sched0 - c.phase_ns) // c.period_ns + 1
            self.miss(c.name, now - t, f"{m - n} activation(s) passed over, the core was late")
            self.state.summary.deadline_misses[c.name] += m - n - 1
            n, t = m, self.due(c, m)
        self.push(t, cls, key, n)

    # -- deadline misses
    def miss(self, name: str, late_ns: int, what: str) -> None:
        s = self.state.summary
        s.deadline_misses[name] = s.deadline_misses.get(name, 0) + 1
        m = self.misses.setdefault(name, _Misses())
        m.count += 1
        m.worst_ns = max(m.worst_ns, late_ns)
        m.what = what
        if self.state.now - m.last_report_ns >= _REPORT_NS:
            self.report(name, m)

    def report(self, name: str, m: _Misses) -> None:
        self.state.emit_event(
            EventKind.DEADLINE_MISS,
            name,
            f"{m.count} missed since the last report, worst {m.worst_ns / 1e6:.3f} ms late: "
            f"{m.what}",
        )
        m.count = m.worst_ns = 0
        m.last_report_ns = self.state.now

    # -- the loop
    def run(self) -> RunSummary:
        state, r = self.state, self.r
        summary = state.summary
        world = r.world
        for c in (*self.sensors, *self.behaviors, *self.effectors):
            self.workers[c.name] = _Worker(c, self.results)
        finished = False
        try:
            self.stamp()
            state.begin()
            for w in self.workers.values():
                w.thread.start()
            # activations count from here, after the sinks opened their files and the
            # threads started, so that the first ones are not late by that much
            self.sched0 = self.clock()
            for t, action, name in r.schedule:
                self.push(self.sched0 + t, _CONTROL, 0, (action == "enable", name))
            if world is not None:
                self.push(self.sched0, _WORLD, 0, 0)
            for cls, comps in (
                (_SENSOR, self.sensors),
                (_BEHAVIOR, self.behaviors),
                (_EFFECTOR, self.effectors),
            ):
                for i, c in enumerate(comps):
                    self.push(self.due(c, 0), cls, i, 0)
            finished = self.loop()
            self.stamp()
            for name, m in self.misses.items():
                if m.count:
                    self.report(name, m)
            for w in self.workers.values():
                if w.busy and w.job_kind != _EFFECTOR:
                    state.fault(
                        w.comp.name,
                        TimeoutError(
                            f"still running the activation of t={w.job_t} at the end of the "
                            f"run ({(state.now - w.job_t) / 1e6:.0f} ms): abandoned"
                        ),
                    )
            summary.end_ns = state.now
            summary.interrupted = not finished
            state.emit_event(EventKind.FINISHED, "agent")
        except BaseException:
            summary.interrupted = True
            summary.end_ns = state.now
            raise
        finally:
            for w in self.workers.values():
                w.inbox.put(None)
            deadline = time.monotonic() + 0.2
            for w in self.workers.values():
                if not w.busy and w.thread.is_alive():
                    w.thread.join(max(0.0, deadline - time.monotonic()))
            state.end()
        return summary

    def loop(self) -> bool:
        """Run until the end time (True) or a stop (False)."""
        flag, heap, results = self.r.flag, self.heap, self.results
        done = getattr(self.r.world, "done", None)
        progress = self.r.progress
        next_progress = self.base
        self.snapshot = getattr(self.r.world, "snapshot", None)
        while True:
            if flag.signum is not None:
                return False
            now = self.clock()
            if now >= self.end_ns:
                return True
            if progress is not None and now >= next_progress:
                progress(now - self.base)
                next_progress = now + 100_000_000
            while True:
                try:
                    item = results.get_nowait()
                except queue.Empty:
                    break
                self.result(*item)
            while heap and heap[0][0] <= now:
                t_due, cls, key, _, payload = heapq.heappop(heap)
                self.fire(t_due, cls, key, payload)
            if done is not None and done():
                return flag.signum is None
            wake = min(heap[0][0] if heap else self.end_ns, self.end_ns)
            wait = min(wake - self.clock(), _MAX_WAIT_NS)
            if wait > 0:
                try:
                    item = results.get(timeout=wait / 1e9)
                except queue.Empty:
                    continue
                self.result(*item)

    def fire(self, t_due: int, cls: int, key: int, payload: Any) -> None:
        state = self.state
        if cls == _EFFECTOR:
            e = self.effectors[key]
            t = self.stamp()
            late = t - t_due
            self.r.lateness.add(e.name, late)
            if late > self.r.late_tolerance * e.period_ns:
                self.miss(e.name, late, f"tick fired late (period {e.period_ns / 1e6:g} ms)")
            out = state.tick(t, e, self.last_value[e.name])
            self.last_value[e.name] = out.value
            w = self.workers[e.name]
            if w.busy:
                if w.pending is None:
                    self.miss(e.name, t - w.job_t, "apply() still busy; newest output kept")
                w.pending = out
            else:
                w.submit(_EFFECTOR, t, _applier(e, out))
            self.push_next(e, cls, key, payload + 1, t)
        elif cls == _ARRIVAL:
            state.arrive(self.stamp(), payload)
        elif cls == _BEHAVIOR:
            b = self.behaviors[key]
            now = self.clock()
            if state.enabled[b.name]:
                self.activate(b, _BEHAVIOR, t_due)
            self.push_next(b, cls, key, payload + 1, max(now, t_due))
        elif cls == _SENSOR:
            s = self.sensors[key]
            now = self.clock()
            self.activate(s, _SENSOR, t_due)
            self.push_next(s, cls, key, payload + 1, max(now, t_due))
        elif cls == _WORLD:
            world = self.r.world
            assert world is not None and self.world_lock is not None
            t = self.stamp()
            with self.world_lock:
                world.step(t, self.r.physics_period_ns)
                snap = self.snapshot(t) if self.snapshot is not None else None
            if snap is not None:
                for sink in state.sinks:
                    sink.world(t, snap)
            nxt = t_due + self.r.physics_period_ns
            if nxt <= t:  # behind: step again at once with the whole elapsed time
                nxt = t + 1
            self.push(nxt, _WORLD, 0, 0)
        else:  # _CONTROL
            self.stamp()
            on, name = payload
            state.set_enabled(name, on)

    def activate(self, c: Sensor | Behavior, kind: int, t_due: int) -> None:
        w = self.workers[c.name]
        if w.busy:
            w.skipped += 1
            self.miss(
                c.name,
                self.clock() - t_due,
                f"still running the activation of t={w.job_t}; this one skipped",
            )
            return
        t = self.stamp()
        self.r.lateness.add(c.name, t - t_due)
        if kind == _SENSOR:
            assert isinstance(c, Sensor)
            w.submit(kind, t, _sampler(c, t, self.world_lock))
        else:
            assert isinstance(c, Behavior)
            w.submit(kind, t, _stepper(c, t, self.state.readings_for(c)))

    def result(self, w: _Worker | None, res: Any, err: BaseException | None) -> None:
        state = self.state
        if w is None:  # a control from another thread
            self.stamp()
            name, on = res
            state.set_enabled(name, on)
            return
        w.busy = False
        c, t = w.comp, w.job_t
        now = self.stamp()
        if w.job_kind == _EFFECTOR:
            if err is not None:
                state.fault(c.name, err)
            if w.pending is not None:
                out, w.pending = w.pending, None
                assert isinstance(c, Effector)
                w.submit(_EFFECTOR, out.t_ns, _applier(c, out))
            return
        if w.skipped:
            m = self.misses.setdefault(c.name, _Misses())
            if m.count:
                m.what = (
                    f"the activation of t={t} took {(now - t) / 1e6:.1f} ms "
                    f"(period {c.period_ns / 1e6:g} ms), {w.skipped} skipped"
                )
        if w.job_kind == _SENSOR:
            if err is not None:
                state.fault(c.name, err)
            else:
                state.reading(Reading(c.name, t, res))
            return
        assert isinstance(c, Behavior)
        if err is not None:
            state.behavior_fault(c, err)
            return
        for ballot in state.accept(c, res):
            due = t + c.latency_ns
            if due <= now:
                state.arrive(self.stamp(), (c.name, ballot, t))
            else:
                self.push(due, _ARRIVAL, 0, (c.name, ballot, t))


def _sampler(s: Sensor, t: int, lock: threading.Lock | None) -> Callable[[], Any]:
    def job() -> Any:
        if lock is None:
            return s.sample(t)
        with lock:
            return s.sample(t)

    return job


def _stepper(b: Behavior, t: int, readings: dict[str, Reading | None]) -> Callable[[], Any]:
    def job() -> Any:
        return list(b.step(t, readings) or ())

    return job


def _applier(e: Effector, out: EffectorOutput) -> Callable[[], Any]:
    def job() -> Any:
        e.apply(out)

    return job


__all__ = ["Lateness", "RealTimeRunner", "run_realtime"]
