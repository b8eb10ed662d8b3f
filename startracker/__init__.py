"""The star-tracker plugin, usable on its own (no MuJoCo): catalogue (:mod:`.catalog`), camera
and sensor (:mod:`.camera`, :mod:`.sensor`), renderer (:mod:`.render`), exclusion and stray light
(:mod:`.exclusion`), centroids (:mod:`.centroid`), lost-in-space identification
(:mod:`.identify`), verification (:mod:`.verify`), attitude solvers (:mod:`.attitude`), tracking
(:mod:`.tracking`), the tracker with its modes (:mod:`.tracker`), a vector-level model
(:mod:`.vector_model`), calibration (:mod:`.calibration`) and the image solver (:mod:`.solver`).
"""
