"""A star camera fitted from its own sky photos (``citlalli camera fit``), and a photo held
against its twin (``citlalli camera compare``).

One module per step, each with its model and source: :mod:`.photo` (the file and its ADC
counts), :mod:`.stars` (solve, match a deep catalogue), :mod:`.geometry` (the lens),
:mod:`.psf` (the point-spread function across the field), :mod:`.background` (block
statistics, photon transfer, hot pixels, fixed pattern), :mod:`.radiometry` (offset,
vignetting, zero point, colour term and each photo's sky), :mod:`.fit` (the steps in order and
the camera they make), :mod:`.compare` (the twin and the figures), :mod:`.figures`. The method
and the held-out figures: ``docs/camera-twin.md``.
"""
