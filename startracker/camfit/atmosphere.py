"""The atmosphere of a photo taken from the ground: its airmass and extinction.

A star camera in orbit sees the stars above the atmosphere; a night-sky test from the ground
sees them dimmed by ``10^(-0.4 k X)`` for the extinction coefficient ``k`` (mag per airmass)
and the airmass ``X`` of the boresight. The fit divides it out, so that the camera's zero
point is the exo-atmospheric one a spacecraft's camera has; ``camera compare`` puts the
photo's own atmosphere back (an exposure condition, like its sky).

* Airmass at altitude ``h`` (deg) above the horizon: Kasten & Young, "Revised optical air mass
  tables and approximation formula", Applied Optics 28(22), 4735 (1989):
  ``X = 1 / (sin h + 0.50572 (h + 6.07995)^-1.6364)``.
* ``k``: Rayleigh scattering, aerosols and ozone over a broad silicon band; 0.15-0.3 mag per
  airmass on a clear night near sea level (Hayes & Latham, ApJ 197, 593, 1975, for the
  components). :data:`DEFAULT_EXTINCTION_MAG_PER_AIRMASS` is the middle of that range; give
  the site's own where it is known.
"""

from __future__ import annotations

import math

from citlalli.errors import check_range

DEFAULT_EXTINCTION_MAG_PER_AIRMASS = 0.2


def airmass(altitude_deg: float) -> float:
    """Kasten & Young's relative airmass at ``altitude_deg`` above the horizon.

    >>> round(airmass(90.0), 4), round(airmass(30.0), 3)
    (0.9997, 1.994)
    """
    h = check_range("altitude_deg", altitude_deg, 0.0, 90.0)
    return 1.0 / (math.sin(math.radians(h)) + 0.50572 * (h + 6.07995) ** -1.6364)


def transmission(altitude_deg: float | None, k_mag_per_airmass: float) -> float:
    """The fraction of a star's light that reaches the camera (1 without an altitude: a
    photo of no known atmosphere is taken as it is)."""
    if altitude_deg is None:
        return 1.0
    check_range("extinction_mag_per_airmass", k_mag_per_airmass, 0.0, 2.0)
    return 10.0 ** (-0.4 * k_mag_per_airmass * airmass(altitude_deg))
