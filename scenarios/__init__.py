"""The application: scenarios as TOML (:mod:`.schema`, :mod:`.dispersions`), the closed-loop
runner (:mod:`.runner`), the controller (:mod:`.controller`), rerun recordings
(:mod:`.recording`), Monte Carlo campaigns (:mod:`.montecarlo`), benchmarks (:mod:`.bench`)
and the ``citlalli`` command line (:mod:`.cli`)."""
