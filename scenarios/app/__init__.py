"""The application built on the engine: the ``citlalli`` command line (:mod:`.cli`, one module
per command: :mod:`.run_cli`, :mod:`.render_cli`, :mod:`.solve_cli`, :mod:`.camera_cli`,
:mod:`.geometry_cli`, :mod:`.demo`; shared flags in :mod:`.cli_args`), Monte Carlo campaigns
(:mod:`.montecarlo`), rerun recordings (:mod:`.recording`), the geometry of a scenario at a
time (:mod:`.geometry`), benchmarks (:mod:`.bench`) and the tracker characterization
(:mod:`.characterize`)."""
