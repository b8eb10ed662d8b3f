"""The modules' examples (``>>>`` in their docstrings) run and give what they show."""

import doctest
import importlib

import pytest

MODULES = [
    "citlalli.errors",
    "citlalli.bounds",
    "citlalli.rotations",
    "citlalli.jsonio",
    "citlalli.timeutil",
    "citlalli.random",
    "citlalli.sim.world",
    "citlalli.sim.magnetorquers",
    "citlalli.sim.ephemeris",
    "citlalli.sim.sensors",
    "citlalli.sim.orbit",
    "citlalli.sim.environment",
    "citlalli.sim.eclipse",
    "citlalli.sim.mujoco_c",
    "citlalli.startracker.centroid",
    "citlalli.startracker.modes",
    "citlalli.startracker.imagecheck",
    "citlalli.scenarios.app.solve_cli",
    "citlalli.scenarios.app.montecarlo",
    "citlalli.scenarios.app.cli_args",
    "citlalli.scenarios.app.cli",
    "citlalli.startracker.startree",
    "citlalli.startracker.verify",
    "citlalli.startracker.camera",
    "citlalli.startracker.camfit.atmosphere",
    "citlalli.startracker.camfit.photometry",
]


@pytest.mark.parametrize("name", MODULES)
def test_module_examples(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0
