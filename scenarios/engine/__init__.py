"""The closed-loop engine: a run built from a scenario (``build``), its clock (``schedule``),
the compiled loop's validated state (``state``) and ticks (``ticks``), the two loop backends
(``backend``: compiled; ``reference``: plain Python), frames with images (``frames``), the
recording hook (``hook``), the summary (``summary``), the progress bar (``progress``), and the
:class:`~citlalli.scenarios.engine.runner.Runner` that joins them (``runner``).
"""
