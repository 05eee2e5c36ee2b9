"""The agent and its deterministic discrete-event scheduler (integer nanoseconds).

**Order of events at equal times** (documented, fixed): scheduled controls, then the world's
physics step, then sensors, behaviors, vote arrivals and effector ticks; within a class,
components in the order they were added to the agent, and arrivals in cast order. So at one
instant sensors sample the world as it is, behaviors see those fresh readings, a zero-latency
vote arrives before the effector tick of the same instant and counts in it (design §2), and
an effector's output drives the world from the next physics step on.

**Jitter.** Activation ``n`` of a component happens at ``phase + n * period + j_n`` with
``j_n`` drawn uniformly from ``[0, jitter_ns]`` by a generator seeded from the run seed and the
component's name alone, so adding a component never changes another one's timing.
"""

from __future__ import annotations

import heapq
import random
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any, Protocol

from ._version import __version__
from .components import Behavior, Component, Effector, Sensor, check_reading
from .errors import ConfigError, PolicyError
from .fusion import FuseContext, Fusion, LiveSet, finish
from .interrupts import describe, is_stop, watch_sigint
from .policies import Policy, get_policy
from .records import EffectorOutput, Event, EventKind, Mode, Reading
from .sinks import RunInfo, RunSummary, Sink
from .stop import StopFlag
from .timeutil import MAX_NS
from .vote import Ballot, Vote, check_ballot

_CONTROL, _WORLD, _SENSOR, _BEHAVIOR, _ARRIVAL, _EFFECTOR = range(6)
_NEVER = 1 << 64  # later than any run's end (times are at most 2**62 past an epoch ns start)


class World(Protocol):
    """A simulated environment stepped at a fixed physics period, independent of the
    components' rates. Optional methods: ``reset(seed)`` at the start of a run,
    ``done() -> bool`` to end the run early, ``snapshot(t_ns) -> Mapping | None`` for ground
    truth sent to sinks, ``metrics() -> dict`` for the summary's ``mission``."""

    def step(self, t_ns: int, dt_ns: int) -> None: ...


class Agent:
    """Sensors, behaviors and effectors, fused by one policy.

    ``policy`` is a registry name (see ``bbs policies``) or ``module:function``; ``supersede``
    gives one vote slot per behavior and effector (design §2). ``policy_config`` maps a
    policy name to the parameters that policy reads from ``FuseContext.config`` (recorded in
    the agent JSON, so a replay under that policy reads the same ones).
    """

    def __init__(
        self,
        *,
        p_max: float = 100.0,
        policy: str = "weighted",
        supersede: bool = True,
        policy_config: Mapping[str, Mapping[str, Any]] | None = None,
    ) -> None:
        if not (isinstance(p_max, int | float) and 0 < p_max < float("inf")):
            raise ConfigError(f"p_max must be a finite number > 0, got {p_max!r}")
        self.p_max = float(p_max)
        self.policy: Policy = get_policy(policy)
        # a policy with parameters is recorded by its canonical name (decay:tau=0.1s)
        self.policy_name = self.policy.name if self.policy.settings else policy
        self.supersede = supersede
        self.policy_config = {k: dict(v) for k, v in (policy_config or {}).items()}
        self.sensors: dict[str, Sensor] = {}
        self.behaviors: dict[str, Behavior] = {}
        self.effectors: dict[str, Effector] = {}
        self._run: RunState | None = None

    def add(self, *components: Component) -> Agent:
        """Add components; names must be unique across the agent."""
        for c in components:
            if c.name in self.sensors or c.name in self.behaviors or c.name in self.effectors:
                raise ConfigError(f"duplicate component name {c.name!r}")
            if isinstance(c, Sensor):
                self.sensors[c.name] = c
            elif isinstance(c, Behavior):
                self.behaviors[c.name] = c
            elif isinstance(c, Effector):
                self.effectors[c.name] = c
            else:
                raise ConfigError(f"cannot add {c!r}: not a Sensor, Behavior or Effector")
        return self

    def describe(self) -> dict[str, Any]:
        """The ``agent`` JSON of the run metadata: every component with its schedule."""
        comps = [*self.sensors.values(), *self.behaviors.values(), *self.effectors.values()]
        out: dict[str, Any] = {"p_max": self.p_max, "components": [c.describe() for c in comps]}
        if self.policy_config:
            out["policy_config"] = self.policy_config
        return out

    def enable(self, name: str) -> None:
        """Switch a behavior on (during a run: from now on, with an ``enabled`` event)."""
        self._set_enabled(name, True)

    def disable(self, name: str) -> None:
        """Switch a behavior off. Its votes already cast stay live until they expire."""
        self._set_enabled(name, False)

    def _set_enabled(self, name: str, on: bool) -> None:
        if name not in self.behaviors:
            raise ConfigError(f"no behavior named {name!r}")
        if self._run is not None:
            self._run.set_enabled(name, on)
        else:
            self.behaviors[name].enabled = on

    def run(
        self,
        duration_ns: int,
        *,
        seed: int = 0,
        sinks: Iterable[Sink] = (),
        world: World | None = None,
        physics_period_ns: int = 10_000_000,
        schedule: Iterable[tuple[int, str, str]] = (),
        scenario: str = "",
        clock: str = "sim",
        progress: Callable[[int], None] | None = None,
        stop: StopFlag | None = None,
    ) -> RunSummary:
        """Run for ``duration_ns`` (or until ``world.done()``) and return the summary.

        ``schedule`` holds ``(t_ns, "enable" | "disable", behavior)`` controls. ``clock="wall"``
        runs in real time: times are Unix epoch ns and the loop sleeps until each event.
        ``progress(t_ns)`` is called about a hundred times over the run. When ``stop`` is
        set (by a signal handler, see :mod:`bbs_replay.stop`, or another thread) the run ends
        between two events, as interrupted, and the summary is returned.
        """
        if (isinstance(duration_ns, bool) or not isinstance(duration_ns, int)
                or not 0 < duration_ns <= MAX_NS):  # fmt: skip
            raise ConfigError(f"duration_ns must be an int in [1, 2**62], got {duration_ns!r}")
        if (isinstance(physics_period_ns, bool) or not isinstance(physics_period_ns, int)
                or not 0 < physics_period_ns <= MAX_NS):  # fmt: skip
            raise ConfigError(
                f"physics_period_ns must be an int in [1, 2**62], got {physics_period_ns!r}"
            )
        if clock not in ("sim", "wall"):
            raise ConfigError(f"clock must be 'sim' or 'wall', got {clock!r}")
        self.check()
        run = RunState(
            self, seed, list(sinks), world, physics_period_ns, clock, scenario, duration_ns
        )
        for t, action, name in schedule:
            if action not in ("enable", "disable") or name not in self.behaviors:
                raise ConfigError(f"bad schedule entry {(t, action, name)!r}")
            run.push_control(t, action == "enable", name)
        self._run = run
        try:
            with watch_sigint():  # a real Ctrl-C stops; user code raising one is its fault
                return run.loop(progress, stop)
        finally:
            self._run = None

    def check(self) -> None:
        """Refuse an agent that cannot run: no effector, or a behavior or effector using an
        unknown sensor."""
        if not self.effectors:
            raise ConfigError("the agent has no effector")
        readers: list[Behavior | Effector] = [*self.behaviors.values(), *self.effectors.values()]
        for c in readers:
            missing = [s for s in c.sensors if s not in self.sensors]
            if missing:
                raise ConfigError(f"{c.kind} {c.name!r} uses unknown sensor(s) {missing}")


class RunState:
    """The mutable state of one run; the agent itself stays configuration.

    Shared by the discrete-event loop below (:meth:`loop`) and the real-time executor
    (:mod:`bbs_replay.realtime`): both stamp times, validate ballots, deliver votes, fuse,
    emit events and call the sinks through these methods, so a simulated and a real-time run
    of one agent give the same kinds of records in the same shapes.
    """

    def __init__(
        self,
        agent: Agent,
        seed: int,
        sinks: list[Sink],
        world: World | None,
        physics_period_ns: int,
        clock: str,
        scenario: str,
        duration_ns: int,
    ) -> None:
        self.agent = agent
        self.seed = seed
        self.sinks = sinks
        self.world = world
        self.physics_period_ns = physics_period_ns
        self.wall = clock == "wall"
        self.base = time.time_ns() if self.wall else 0
        self.end_ns = self.base + duration_ns
        self.info = RunInfo(
            package_version=__version__,
            policy=agent.policy_name,
            p_max=agent.p_max,
            supersede=agent.supersede,
            seed=seed,
            duration_ns=duration_ns,
            agent=agent.describe(),
            scenario=scenario,
            clock=clock,
            start_ns=self.base,
        )
        self.sensors = list(agent.sensors.values())
        self.behaviors = list(agent.behaviors.values())
        self.effectors = list(agent.effectors.values())
        self.effector_names = frozenset(agent.effectors)
        self.enabled = {b.name: b.enabled for b in self.behaviors}
        self.sampling = {c.name: True for c in self.sensors}
        self.fields = {c.name: c.fields for c in self.sensors}
        self.restarts = dict.fromkeys(agent.behaviors, 0)
        self.latest: dict[str, Reading | None] = dict.fromkeys(agent.sensors)
        policy = agent.policy
        self.live = {
            e.name: LiveSet(
                supersede=policy.uses_supersede(agent.supersede),
                consume_once=policy.live_rule == "consume_once",
            )
            for e in self.effectors
        }
        config = agent.policy_config.get(policy.name, {})
        ranks = {b.name: b.rank for b in self.behaviors if b.rank is not None}
        self.ctx = {
            e.name: FuseContext(0, agent.p_max, e.name, e.lo, e.hi, config=config, ranks=ranks)
            for e in self.effectors
        }
        self.effector_index = {e.name: i for i, e in enumerate(self.effectors)}
        # event-driven effectors: the instant of their pending tick, and its trigger
        self.pending_tick: dict[str, int] = {}
        self.trigger: dict[str, Vote] = {}
        self.rngs = {
            c.name: random.Random(f"{seed}/{c.kind}/{c.name}")
            for c in (*self.sensors, *self.behaviors, *self.effectors)
            if c.jitter_ns
        }
        self.heap: list[tuple[int, int, int, int, Any]] = []
        self.counter = 0
        self.seq = 0
        self.now = self.base
        self.summary = RunSummary()
        self.started: list[Component] = []
        self.ended = False

    # -- scheduling
    def push(self, t: int, cls: int, key: int, payload: Any) -> None:
        self.counter += 1
        heapq.heappush(self.heap, (t, cls, key, self.counter, payload))

    def push_control(self, t: int, on: bool, name: str) -> None:
        self.push(self.base + t, _CONTROL, 0, (on, name))

    def activation(self, c: Component, n: int) -> int:
        t = self.base + c.phase_ns + n * c.period_ns
        if c.jitter_ns:
            t += self.rngs[c.name].randint(0, c.jitter_ns)
        return t

    # -- emitting
    def emit_event(self, kind: str, component: str, detail: str = "") -> None:
        ev = Event(self.now, kind, component, detail)
        self.summary.events += 1
        for s in self.sinks:
            s.event(ev)

    def set_enabled(self, name: str, on: bool) -> None:
        if self.enabled[name] != on:
            self.enabled[name] = on
            self.emit_event(EventKind.ENABLED if on else EventKind.DISABLED, name)

    # -- start and end, shared with the real-time executor
    def begin(self) -> None:
        """Start the sinks, set every component up, reset the world, emit ``started``."""
        for s in self.sinks:
            s.start(self.info)
        for c in (*self.sensors, *self.behaviors, *self.effectors):
            self.started.append(c)
            self.start_component(c)
        world = self.world
        if world is not None and hasattr(world, "reset"):
            world.reset(self.seed)
        self.emit_event(EventKind.STARTED, "agent", f"policy={self.agent.policy_name}")

    def end(self) -> None:
        """Shut every started component down, take the world's metrics, finish the sinks
        (exactly once, also after an error)."""
        if self.ended:
            return
        self.ended = True
        for c in self.started:
            try:
                c.shutdown()
            except BaseException as err:  # shutdown must not mask the run's own outcome
                if is_stop(err):
                    raise
                self.fault(c.name, err, "shutdown: ")
        world = self.world
        if world is not None and hasattr(world, "metrics"):
            self.summary.mission = dict(world.metrics())
        for s in self.sinks:
            s.finish(self.summary)

    # -- the discrete-event loop
    def loop(
        self, progress: Callable[[int], None] | None, stop: StopFlag | None = None
    ) -> RunSummary:
        world, summary = self.world, self.summary
        try:
            self.begin()
            # the world's optional hooks, looked up once rather than at every physics step
            snapshot = getattr(world, "snapshot", None)
            done = getattr(world, "done", None)
            for cls, comps in (
                (_SENSOR, self.sensors),
                (_BEHAVIOR, self.behaviors),
                (_EFFECTOR, self.effectors),
            ):
                for i, c in enumerate(comps):
                    if isinstance(c, Effector) and c.event_driven:
                        continue  # ticks on arrivals (see arrive)
                    self.push(self.activation(c, 0), cls, i, 0)
            stopped_early = False
            step = max(1, (self.end_ns - self.base) // 100)
            next_progress = self.base + step
            # The loop below runs once per event (about 200 per simulated second for the
            # boat), so its hot names are locals. The world's physics step, the most frequent
            # event, is not in the heap: its next instant is ``world_t``, and it goes before
            # the heap's first event when that is later, or at the same instant of a later
            # class (only controls sort before it): the order of the heap with it inside.
            heap, heappop = self.heap, heapq.heappop
            end_ns, period = self.end_ns, self.physics_period_ns
            sinks = self.sinks
            world_t = self.base if world is not None else _NEVER
            while True:
                if heap:
                    top = heap[0]
                    t = top[0]
                    in_world = world_t < t or (world_t == t and top[1] > _WORLD)
                    if in_world:
                        t = world_t
                else:
                    t, in_world = world_t, True
                if t >= end_ns:
                    break
                if stop is not None and stop.signum is not None:
                    summary.interrupted = True
                    stopped_early = True
                    break
                if in_world:
                    cls = _WORLD
                else:
                    t, cls, key, _, payload = heappop(heap)
                if self.wall:
                    delay = t - time.time_ns()
                    if delay > 0:
                        time.sleep(delay / 1e9)
                self.now = t
                if progress is not None and t >= next_progress:
                    progress(t - self.base)
                    next_progress = t + step
                if cls == _WORLD:
                    assert world is not None
                    world.step(t, period)
                    # no sink, no snapshot: nothing would receive it (and a world must not
                    # depend on being asked for one)
                    snap = snapshot(t) if snapshot is not None and sinks else None
                    if snap is not None:
                        for s in sinks:
                            s.world(t, snap)
                    if done is not None and done():
                        stopped_early = True
                        break
                    world_t = t + period
                elif cls == _ARRIVAL:
                    self.arrive(t, payload)
                elif cls == _EFFECTOR:
                    e = self.effectors[key]
                    last = e.last.value if e.last is not None else None
                    if payload < 0:  # an event-driven effector's tick on arrivals
                        out = self.event_tick(t, e, last)
                        if out is not None:
                            self.apply(e, out)
                        continue
                    self.apply(e, self.tick(t, e, last))
                    self.push(self.activation(e, payload + 1), cls, key, payload + 1)
                elif cls == _BEHAVIOR:
                    b = self.behaviors[key]
                    if self.enabled[b.name]:
                        self.behave(t, b)
                    self.push(self.activation(b, payload + 1), cls, key, payload + 1)
                elif cls == _SENSOR:
                    self.sense(t, self.sensors[key])
                    self.push(
                        self.activation(self.sensors[key], payload + 1), cls, key, payload + 1
                    )
                else:  # _CONTROL
                    on, name = payload
                    self.set_enabled(name, on)
            summary.end_ns = self.now if stopped_early else self.end_ns
            self.emit_event(EventKind.FINISHED, "agent")
        except BaseException:
            summary.interrupted = True
            summary.end_ns = self.now
            raise
        finally:
            self.end()
        return summary

    # -- one event each, shared with the real-time executor
    def start_component(self, c: Component) -> None:
        """``setup()`` at the start of the run. One that raises is that component's fault:
        a sensor then never samples, a behavior is disabled, an effector still fuses (the
        runtime does that) and still hands its outputs to ``apply``."""
        try:
            c.setup()
        except BaseException as err:
            if is_stop(err):
                raise
            self.fault(c.name, err, "setup: ")
            if isinstance(c, Sensor):
                self.sampling[c.name] = False
            elif isinstance(c, Behavior):
                self.set_enabled(c.name, False)

    def sense(self, t: int, sensor: Sensor) -> None:
        if not self.sampling[sensor.name]:
            return
        try:
            data = sensor.sample(t)
        except BaseException as err:
            if is_stop(err):
                raise
            self.fault(sensor.name, err)
            return
        self.reading(Reading(sensor.name, t, data))

    def reading(self, reading: Reading) -> None:
        """Keep a sensor's new reading as its latest and send it to the sinks. A reading
        that does not fit the sensor's declared fields is the sensor's fault: the previous
        reading stays the latest."""
        bad = check_reading(self.fields[reading.sensor], reading.data)
        if bad is not None:
            self.summary.faults[reading.sensor] = self.summary.faults.get(reading.sensor, 0) + 1
            self.emit_event(EventKind.FAULT, reading.sensor, f"reading {bad}")
            return
        self.latest[reading.sensor] = reading
        self.summary.readings += 1
        for s in self.sinks:
            s.reading(reading)

    def readings_for(self, b: Behavior) -> dict[str, Reading | None]:
        """The latest reading of each sensor ``b`` uses."""
        return {name: self.latest[name] for name in b.sensors}

    def behave(self, t: int, b: Behavior) -> None:
        try:
            ballots = list(b.step(t, self.readings_for(b)) or ())
        except BaseException as err:
            if is_stop(err):
                raise
            self.behavior_fault(b, err)
            return
        for ballot in self.accept(b, ballots):
            self.push(t + b.latency_ns, _ARRIVAL, 0, (b.name, ballot, t))

    def behavior_fault(self, b: Behavior, err: BaseException) -> None:
        """A behavior's step raised: a ``fault`` event, then ``setup()`` again and a
        ``restarted`` event (``on_fault="restart"``, within ``max_restarts``) or disabled."""
        self.fault(b.name, err)
        if b.on_fault == "restart" and self.restarts[b.name] < b.max_restarts:
            self.restarts[b.name] += 1
            try:
                b.setup()
            except BaseException as err2:
                if is_stop(err2):
                    raise
                self.fault(b.name, err2, "setup: ")
                self.set_enabled(b.name, False)
            else:
                self.emit_event(
                    EventKind.RESTARTED,
                    b.name,
                    f"restart {self.restarts[b.name]} of {b.max_restarts}",
                )
        else:
            self.set_enabled(b.name, False)

    def accept(self, b: Behavior, ballots: Iterable[Any]) -> list[Ballot]:
        """The ballots that keep the vote rules; each bad one is a ``refused_vote`` event
        naming the field, and counted."""
        p_max = self.agent.p_max
        good = []
        for ballot in ballots:
            bad = check_ballot(ballot, p_max, self.effector_names)
            if bad is not None:
                field, problem = bad
                self.summary.refused[b.name] = self.summary.refused.get(b.name, 0) + 1
                self.emit_event(EventKind.REFUSED_VOTE, b.name, f"{field} {problem}")
                continue
            good.append(ballot)
        return good

    def arrive(self, t: int, payload: tuple[str, Any, int]) -> None:
        """Deliver a vote at ``t``: it gets the next ``seq`` and enters its live set. Votes
        must arrive in time order."""
        behavior, ballot, cast = payload
        vote = Vote(
            behavior,
            ballot.effector,
            float(ballot.value),
            float(ballot.priority),
            ballot.lifetime_ns,
            cast,
            t,
            self.seq,
        )
        self.seq += 1
        self.live[vote.effector].add(vote)
        self.summary.votes += 1
        for s in self.sinks:
            s.vote(vote)
        if self.agent.effectors[vote.effector].event_driven:
            # one tick per instant, after every arrival of that instant (ticks sort after
            # arrivals at equal times); its trigger is the latest of them
            self.trigger[vote.effector] = vote
            if self.pending_tick.get(vote.effector) != t:
                self.pending_tick[vote.effector] = t
                self.push(t, _EFFECTOR, self.effector_index[vote.effector], -1)

    def tick(self, t: int, e: Effector, last: float | None) -> EffectorOutput:
        """Fuse ``e``'s live votes at ``t`` (``last``: its previous output, for the idle
        rule), send the output to the sinks and return it; the caller applies it."""
        fusion, n_live = self.fuse(t, e, None)
        return self.output(t, e, fusion, n_live, last)

    def event_tick(self, t: int, e: Effector, last: float | None) -> EffectorOutput | None:
        """An event-driven effector's tick at ``t``, the instant votes arrived (its trigger
        the latest of them): as :meth:`tick`, but no output when the policy is idle."""
        fusion, n_live = self.fuse(t, e, self.trigger.get(e.name))
        if fusion.value is None:
            return None  # an event-driven effector outputs nothing when its policy is idle
        return self.output(t, e, fusion, n_live, last)

    def fuse(self, t: int, e: Effector, trigger: Vote | None) -> tuple[Fusion, int]:
        """The policy's answer for ``e`` at ``t`` and the number of live votes."""
        live = self.live[e.name].live(t)
        ctx = self.ctx[e.name]
        ctx.t_ns = t
        ctx.trigger = trigger
        if e.sensors:
            ctx.readings = {name: self.latest[name] for name in e.sensors}
        try:
            fusion = self.agent.policy.run(live, ctx)
        except PolicyError as err:
            self.fault(e.name, err)
            fusion = Fusion(None, Mode.IDLE)
        return fusion, len(live)

    def output(
        self, t: int, e: Effector, fusion: Fusion, n_live: int, last: float | None
    ) -> EffectorOutput:
        """Apply the idle rule and the clamp, send the output to the sinks and return it."""
        value, mode, winner, clamped = finish(fusion, e.lo, e.hi, e.idle, last)
        out = EffectorOutput(e.name, t, value, mode, n_live, winner, clamped)
        self.summary.outputs += 1
        for s in self.sinks:
            s.output(out)
        return out

    def apply(self, e: Effector, out: EffectorOutput) -> None:
        """Hand ``out`` to the effector; ``apply``/``on_output`` is user code: one that
        raises is the effector's fault and the effector goes on."""
        try:
            e.apply(out)
        except BaseException as err:
            if is_stop(err):
                raise
            self.fault(e.name, err, "apply: ")

    def fault(self, name: str, err: BaseException, where: str = "") -> None:
        self.summary.faults[name] = self.summary.faults.get(name, 0) + 1
        self.emit_event(EventKind.FAULT, name, where + describe(err))
