"""Scenario files: built-ins, loading, and one-line refusals of bad files."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from bbs_replay import ConfigError
from bbs_replay.sim import load_scenario, parse_scenario, scenario_names

FIXTURES = Path(__file__).parent.parent / "fixtures" / "scenarios"
PACKAGED = Path(__file__).parent.parent / "bbs_replay" / "sim" / "scenarios"

MINIMAL = """
[[world.buoys]]
x = 30.0
y = 10.0
"""


def test_builtins_are_listed_and_load() -> None:
    names = scenario_names()
    assert "default" in names and "harder" in names
    for name in names:
        sc = load_scenario(name)
        assert sc.name == name
        assert sc.text.startswith("#") and "[scenario]" in sc.text
        assert sc.policy == "weighted"
        assert isinstance(sc.seed, int) and isinstance(sc.duration_ns, int)
        assert sc.p_max == 100.0


def test_default_scenario_values() -> None:
    sc = load_scenario("default")
    assert sc.duration_ns == 240 * 10**9
    assert sc.physics_period_ns == 10_000_000
    world = sc.config.world
    assert len(world.buoys) == 7
    assert any(o.vx or o.vy for o in world.obstacles), "at least one moving craft"
    assert any(not (o.vx or o.vy) for o in world.obstacles), "at least one rock"


@pytest.mark.parametrize("name", ["default", "harder", "fast_voter"])
def test_fixture_copies_match_the_packaged_builtins(name: str) -> None:
    assert (FIXTURES / f"{name}.toml").read_text() == (PACKAGED / f"{name}.toml").read_text()
    assert load_scenario(str(FIXTURES / f"{name}.toml")).config == load_scenario(name).config


def test_minimal_file_takes_defaults(tmp_path: Path) -> None:
    p = tmp_path / "mini.toml"
    p.write_text(MINIMAL)
    sc = load_scenario(str(p))
    assert sc.name == "unnamed"
    assert sc.config.behaviors.avoid_obstacle.rate_hz == 10.0
    assert sc.config.world.buoys[0].color == "red"


@pytest.mark.parametrize(
    ("fixture", "message"),
    [
        ("unknown_key.toml", "unknown_key.toml: unknown key 'sensors.sonar.rat'"),
        ("negative_rate.toml", "behaviors.track_buoy.rate_hz: must be >= 0.001, got -5"),
        (
            "buoy_outside.toml",
            "buoy_outside.toml: world.buoys[2]: buoy at y=45 is outside the canal (0..30)",
        ),
        (
            "wrong_type.toml",
            "scenario.duration_s: expected a number, got string 'four minutes'",
        ),
    ],
)
def test_bad_fixture_files_are_refused_with_one_line(fixture: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_scenario(str(FIXTURES / "bad" / fixture))
    text = str(info.value)
    assert message in text
    assert "\n" not in text


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ("[boat]\nmax_speed_mps = -3.0\n", "boat.max_speed_mps: must be > 0, got -3"),
        ("[sensors.camera]\nrate_hz = true\n", "sensors.camera.rate_hz: expected a number"),
        ("[sensors.sonar]\nbeams = 9.5\n", "sensors.sonar.beams: expected an integer"),
        ("[sensors.sonar]\nbeams = 1\n", "sensors.sonar.beams: must be >= 2, got 1"),
        ("[sensors.camera]\np_detect = 1.5\n", "sensors.camera.p_detect: must be <= 1"),
        ("[scenario]\npolicy = 'nope'\n", "scenario.policy: unknown policy 'nope'"),
        ("[scenario]\nname = 'Bad Name'\n", "scenario.name: 'Bad Name' must match"),
        ("[behaviors.cruise]\npriority = 150.0\n", "above scenario.p_max (100)"),
        ("[sensors.camera]\nrate_hz = 10.0\njitter_ms = 100.0\n", "jitter_ms: must be <"),
        ("[world]\nstart = 3\n", "world.start: expected a table, got integer"),
        ("[behaviors]\nfly = {}\n", "unknown key 'behaviors.fly'"),
        ("[[world.obstacles]]\nname = 'rock'\nx = 10.0\ny = 29.5\n", "world.obstacles[0]"),
        ("[[world.obstacles]]\nx = 10.0\ny = 15.0\n", "world.obstacles[0].name: missing"),
        ("[sensors.sonar]\nrange_m = 5.0\n", "shorter than behaviors.avoid_obstacle.safe_m"),
    ],
)
def test_bad_values_are_refused_naming_the_key(tmp_path: Path, extra: str, message: str) -> None:
    p = tmp_path / "scenario.toml"
    p.write_text(MINIMAL + extra)
    with pytest.raises(ConfigError, match=r"scenario\.toml: ") as info:
        load_scenario(str(p))
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_buoy_colour_and_count_are_checked() -> None:
    with pytest.raises(ConfigError, match=r"world.buoys\[0\].color: must be one of red, green"):
        parse_scenario("[[world.buoys]]\nx = 1.0\ny = 2.0\ncolor = 'blue'\n", source="s.toml")
    with pytest.raises(ConfigError, match="world.buoys: at least one buoy is required"):
        parse_scenario("", source="s.toml")


def test_unreadable_inputs_are_one_line_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no scenario 'nosuch'.*built-in.*default"):
        load_scenario("nosuch")
    with pytest.raises(ConfigError, match="missing.toml: no such scenario file"):
        load_scenario(str(tmp_path / "missing.toml"))
    p = tmp_path / "broken.toml"
    p.write_text("[world\n")
    with pytest.raises(ConfigError, match="broken.toml: invalid TOML"):
        load_scenario(str(p))


def test_parse_scenario_round_trips_the_recorded_text() -> None:
    sc = load_scenario("default")
    again = parse_scenario(sc.text, source="<log>")
    assert again.config == sc.config and again.text == sc.text


@pytest.mark.parametrize(
    ("text", "words"),
    [
        (
            "[behaviors.cruise]\nlifetime_s = 1e-12\n",
            "behaviors.cruise.lifetime_s: must be >= 0.001",
        ),
        ("[scenario]\nphysics_hz = 1e-9\n", "scenario.physics_hz: must be >= 1"),
    ],
)
def test_values_the_runtime_cannot_use_are_refused(text: str, words: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(words)):
        parse_scenario(text, source="s.toml")
