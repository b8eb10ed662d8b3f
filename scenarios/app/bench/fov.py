"""The field-of-view conditions of the lost-in-space benchmarks (known, told off, unknown)."""

from __future__ import annotations

#: The approximate-FOV condition: the solvers are told a FOV this much too wide, and that it
#: is known to within 10 % (citlalli's ``focal_known=False`` with the hint; tetra3rs's
#: ``fov_max_error_deg``).
FOV_HINT_ERROR = 0.05


FOV_TOLERANCE = 0.10


def hinted_geometry(geometry, error: float):
    """The camera as a user who knows its FOV to ``error`` (relative) describes it."""
    return geometry.with_(fx=geometry.fx / (1.0 + error), fy=geometry.fy / (1.0 + error))


#: ``hint_error`` of an unknown FOV (citlalli tries its range; tetra3rs is told the middle of
#: its 8-30 deg database with no tolerance).
UNKNOWN_FOV = "unknown"


UNKNOWN_FOV_ESTIMATE_DEG = 19.0


#: The camera of the unknown-FOV rows (none of ``FOV_GUESSES_DEG``: no head start).
UNKNOWN_CAMERA_FOV_DEG = 12.5


#: Cameras of the approximate-FOV rows besides the 15 deg one: the database's range.
OTHER_CAMERA_FOVS_DEG = (8.0, 20.0, 30.0)
