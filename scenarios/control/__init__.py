"""Attitude control: the built-in controller (:mod:`.controller`: PD on the estimate, wheel
allocation, the timeline's modes) and the reference attitudes of its modes: constant body
rate (:mod:`.rate_mode`), nadir, Sun and ground-target pointing (:mod:`.pointing`, the plain
statement, and :mod:`.pointing_kernels`, the compiled form the loop calls)."""
