"""The grid of a sweep: seed lists, --set keys checked against the scenario schema, settings
applied to the scenario text, run ids."""

from __future__ import annotations

import tomllib

import pytest

from bbs_replay.errors import ConfigError
from bbs_replay.fleet import Grid, apply_setting, parse_seeds, parse_settings
from bbs_replay.fleet.grid import dump_toml
from bbs_replay.sim import load_scenario, parse_scenario


@pytest.mark.parametrize(
    ("text", "want"),
    [("0-7", list(range(8))), ("3", [3]), ("0,3,5-7", [0, 3, 5, 6, 7]), (" 2 , 1 ", [1, 2])],
)
def test_seed_lists_and_ranges_are_inclusive(text: str, want: list[int]) -> None:
    assert parse_seeds(text) == want


@pytest.mark.parametrize("text", ["", "7-0", "a-b", "-3", "1,,2", "1-2-3", "0-99999999"])
def test_a_bad_seed_list_is_one_clear_error(text: str) -> None:
    with pytest.raises(ConfigError, match="--seeds"):
        parse_seeds(text)


def test_settings_are_typed_by_the_scenario_schema() -> None:
    got = parse_settings(
        ["behaviors.track_buoy.priority=10,20.5", "behaviors.wander.enabled=false"]
    )
    assert got == [("behaviors.track_buoy.priority", [10.0, 20.5]),
                   ("behaviors.wander.enabled", [False])]  # fmt: skip
    assert all(isinstance(v, float) for v in got[0][1])


def test_an_unknown_key_suggests_the_closest_ones() -> None:
    with pytest.raises(ConfigError, match=r"did you mean .*avoid_obstacle\.priority_low"):
        parse_settings(["behaviors.avoid_obstacle.priority=10,20"])
    with pytest.raises(ConfigError, match="unknown scenario key"):
        parse_settings(["behavior.cruise.speed_mps=1"])


@pytest.mark.parametrize(
    ("item", "match"),
    [
        ("behaviors.cruise.priority=fast", "expected a number"),
        ("behaviors.cruise=1", "is a table"),
        ("behaviors.cruise.priority", "KEY=VALUE"),
        ("scenario.seed=1,2", "--seeds"),
        ("world.buoys=1", r"world\.buoys is a list; name one entry's key, e\.g\. world\.buoys\["),
        ("world.current[0].vx=1", r"world\.current is not a list"),
        ("world.buoys[1]=1", "is a table"),
        ("world.buoys[1].nope=1", r"'world\.buoys\[1\]' has no key 'nope'"),
    ],
)
def test_bad_settings_are_refused(item: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        parse_settings([item])


def test_a_setting_out_of_bounds_is_refused_when_applied() -> None:
    sc = load_scenario("default")
    with pytest.raises(ConfigError, match=r"--set behaviors\.cruise\.priority=500.*p_max"):
        apply_setting(sc, {"behaviors.cruise.priority": 500.0})


def test_toml_written_back_reads_as_the_same_data() -> None:
    for name in ("default", "harder"):
        sc = load_scenario(name)
        data = tomllib.loads(sc.text)
        assert tomllib.loads(dump_toml(data)) == data
        assert parse_scenario(dump_toml(data)).config == sc.config


def test_a_setting_changes_only_its_key_and_no_setting_keeps_the_text() -> None:
    sc = load_scenario("default")
    assert apply_setting(sc, {}) is sc
    new = apply_setting(sc, {"behaviors.track_buoy.priority": 45.0})
    assert new.config.behaviors.track_buoy.priority == 45.0
    assert new.config.world == sc.config.world


def test_an_entry_of_a_list_of_tables_is_set_by_its_index() -> None:
    sc = load_scenario("default")
    [(key, values)] = parse_settings(["world.buoys[2].x=40,50"])
    assert (key, values) == ("world.buoys[2].x", [40.0, 50.0])
    new = apply_setting(sc, {key: 50.0})
    assert new.config.world.buoys[2].x == 50.0
    assert new.config.world.buoys[2].y == sc.config.world.buoys[2].y
    assert [b for i, b in enumerate(new.config.world.buoys) if i != 2] == [
        b for i, b in enumerate(sc.config.world.buoys) if i != 2]  # fmt: skip
    assert apply_setting(sc, {"world.obstacles[0].radius": 1.25}).config.world.obstacles[
        0].radius == 1.25  # fmt: skip
    n = len(sc.config.world.buoys)
    with pytest.raises(ConfigError, match=rf"world\.buoys has {n} entries in default\.toml"):
        apply_setting(sc, {f"world.buoys[{n}].x": 1.0})
    with pytest.raises(ConfigError, match=r"world\.buoys\[2\]: buoy at x=900 is outside the canal"):
        apply_setting(sc, {"world.buoys[2].x": 900.0})


def test_the_grid_is_policy_then_setting_then_seed_with_stable_ids() -> None:
    sc = load_scenario("default")
    sweeps = parse_settings(["behaviors.cruise.speed_mps=1.5,2"])
    grid = Grid.build(sc, [0, 1], ["weighted", "priority_wta"], sweeps)
    runs = grid.runs()
    assert [(r.policy, r.setting_label, r.seed) for r in runs][:3] == [
        ("weighted", "behaviors.cruise.speed_mps=1.5", 0),
        ("weighted", "behaviors.cruise.speed_mps=1.5", 1),
        ("weighted", "behaviors.cruise.speed_mps=2", 0),
    ]
    assert len({r.run_id for r in runs}) == 8
    assert [r.run_id for r in Grid.build(sc, [0, 1], ["weighted", "priority_wta"], sweeps).runs()
            ] == [r.run_id for r in runs]  # fmt: skip


def test_a_logs_scenario_naming_a_module_policy_is_not_imported_without_trust() -> None:
    from types import SimpleNamespace

    from bbs_replay.errors import PolicyError
    from bbs_replay.fleet import scenario_of

    text = load_scenario("default").text.replace(
        'policy = "weighted"', 'policy = "no_such_module_xyz:fuse"'
    )
    log = SimpleNamespace(config=SimpleNamespace(scenario=text))
    with pytest.raises(PolicyError, match="never imported"):
        scenario_of(log, "x.mcap")
