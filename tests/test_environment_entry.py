"""``[environment]`` in a scenario file (scenarios/environment_entry.py): defaults, choices
and ranges declared once on :class:`~citlalli.sim.environment.EnvironmentConfig`, bad values
refused naming the file, the field and what is allowed."""

import pytest

from citlalli.errors import ConfigError
from citlalli.scenarios.schema import parse_scenario
from citlalli.sim.environment import EnvironmentConfig


def _env(source: str = "x.toml", epoch: str = "2026-03-20T00:00:00Z", **table):
    d = {"name": "x", "epoch_utc": epoch, "environment": table}
    return parse_scenario(d, source).environment


def test_defaults_are_igrf_and_msis_at_moderate_activity():
    env = parse_scenario({"name": "x"}).environment
    assert env == EnvironmentConfig()
    assert (env.magnetic_field, env.atmosphere) == ("igrf", "msis")
    assert (env.f107, env.f107a, env.ap) == (150.0, 150.0, 15.0)


def test_a_table_sets_the_models_and_the_activity():
    env = _env(magnetic_field="dipole", atmosphere="exponential", f107=70, f107a=72.5, ap=4)
    assert env == EnvironmentConfig("dipole", "exponential", 70.0, 72.5, 4.0)
    assert isinstance(env.f107, float)


@pytest.mark.parametrize(
    "table, message",
    [
        ({"magnetic_field": "wmm"}, r"x.toml: environment.magnetic_field = 'wmm'.*igrf, dipole"),
        ({"atmosphere": "jb2008"}, r"x.toml: environment.atmosphere .*msis, exponential"),
        ({"f107": 500.0}, r"x.toml: environment.f107 = 500.0 .*>= 50 and <= 400"),
        ({"f107a": 10}, r"x.toml: environment.f107a = 10 .*>= 50 and <= 400"),
        ({"ap": -1.0}, r"x.toml: environment.ap = -1.0 .*>= 0 and <= 400"),
        ({"f107": "high"}, r"x.toml: environment.f107"),
        ({"density": 1e-12}, r"x.toml: environment.density"),
    ],
)
def test_bad_values_name_the_file_the_field_and_the_range(table, message):
    with pytest.raises(ConfigError, match=message):
        _env(**table)


def test_the_same_bounds_hold_from_python():
    with pytest.raises(ConfigError, match=r"environment.f107 = 20.0 .*>= 50 and <= 400"):
        EnvironmentConfig(f107=20.0)
    with pytest.raises(ConfigError, match=r"environment.magnetic_field"):
        EnvironmentConfig(magnetic_field="IGRF")


def test_igrf_refuses_a_run_past_2030_and_the_dipole_flies_it():
    with pytest.raises(ConfigError, match=r"x.toml: epoch_utc = '2030-06-01T00:00:00Z'.*IGRF-14"):
        _env(epoch="2030-06-01T00:00:00Z")
    assert _env(epoch="2030-06-01T00:00:00Z", magnetic_field="dipole").magnetic_field == "dipole"
