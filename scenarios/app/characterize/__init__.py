"""``citlalli characterize``: a star tracker measured like a datasheet (docs/characterize.md).

One module per measurement, each with its method in its docstring: :mod:`.sky` (lost in space
over the sky), :mod:`.rate` (accuracy and lost in space against rate, the tracking envelope),
:mod:`.handoff` (loss of track and reacquisition), :mod:`.ttff` (time to first fix),
:mod:`.availability` (one orbit); :mod:`.stats` (every figure's interval), :mod:`.campaign`
(the sections in order), :mod:`.report` and :mod:`.plots` (report.md, report.json, PNGs),
:mod:`.cli` (the command). :mod:`.flights` is the one seam with the rest of the application
(scenarios, plugins, the closed-loop runner, worker processes).
"""
