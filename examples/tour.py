from bbs_replay import Agent, Ballot, Behavior, Effector, Idle, MemorySink, Sensor, hz, seconds


class Wall:
    """A toy world: the robot drives towards a wall 10 m ahead at the commanded speed."""

    def __init__(self) -> None:
        self.x, self.speed = 0.0, 0.0

    def reset(self, seed: int) -> None:
        self.x, self.speed = 0.0, 0.0

    def step(self, t_ns: int, dt_ns: int) -> None:
        self.x += self.speed * dt_ns / 1e9


world = Wall()


class Range(Sensor):
    fields = {"range_m": "double"}

    def sample(self, t_ns):
        return {"range_m": 10.0 - world.x}


class Cruise(Behavior):
    def step(self, t_ns, readings):
        return [Ballot("speed", 1.5, priority=1.0, lifetime_ns=seconds(0.5))]


class Brake(Behavior):
    def step(self, t_ns, readings):
        r = readings["range"]
        if r is None or r.data["range_m"] > 4.0:
            return None
        # priority rises as the wall comes closer; maximum priority (override) under 1 m
        prio = 100.0 if r.data["range_m"] < 1.0 else 10.0 / r.data["range_m"]
        return [Ballot("speed", 0.0, priority=prio, lifetime_ns=seconds(0.3))]


def drive(out):
    world.speed = out.value


agent = Agent(p_max=100.0, policy="weighted")
agent.add(
    Range("range", hz(20)),
    Cruise("cruise", hz(2)),
    Brake("brake", hz(10), sensors=["range"]),
    Effector("speed", hz(10), lo=0.0, hi=2.0, idle=Idle.fixed(0.0), on_output=drive),
)
log = MemorySink()
summary = agent.run(seconds(20), seed=1, sinks=[log], world=world)

last = log.outputs_of("speed")[-1]
print(
    f"{summary.votes} votes, {summary.outputs} outputs; stopped {10 - world.x:.2f} m "
    f"from the wall; last speed {last.value:.3f} ({last.mode.name}, winner {last.winner})"
)
