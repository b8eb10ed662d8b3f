"""Scenarios as data and what flies them.

This package holds the scenario definition: the TOML schema (:mod:`.schema`, one small parser
per table, :mod:`.tomlfile`, :mod:`.pointing_entry`), dispersions (:mod:`.dispersions`), the
plugin contract (:mod:`.interfaces`, :mod:`.plugins`) and the built-in scenarios (``*.toml``).
Its three folders:

* :mod:`.engine`: the closed loop that flies a scenario (build, schedule, the compiled and the
  reference loop, frames, summary, progress, the :class:`~.engine.runner.Runner`);
* :mod:`.control`: the attitude controller and the timeline's reference modes (inertial,
  slew, rate, nadir, Sun, ground target);
* :mod:`.app`: the application built on them: the ``citlalli`` command line, Monte Carlo
  campaigns, rerun recordings, benchmarks (:mod:`.app.bench`) and the tracker
  characterization (:mod:`.app.characterize`).
"""
