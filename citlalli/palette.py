"""One palette for everything citlalli draws: the rerun recording, the Monte Carlo report and
the characterization plots (``from citlalli.palette import AXIS, SERIES, hex_``).

The hues are Okabe and Ito's colour-blind-safe set, darkened where needed so that every colour
keeps a contrast ratio of at least 2 (WCAG's definition) against both a white background
(rerun's light theme, matplotlib's default) and a near-black one (rerun's dark theme); yellow
and sky blue, which vanish on white, are left out. One hue per axis or per wheel: an estimate
and its truth share the hue, told apart by shade (:func:`shade`) and line width.
"""

from __future__ import annotations

Rgb = tuple[int, int, int]
Rgba = tuple[int, int, int, int]

BLUE: Rgb = (0, 114, 178)
VERMILION: Rgb = (213, 94, 0)
GREEN: Rgb = (0, 150, 110)
PURPLE: Rgb = (190, 100, 160)
ORANGE: Rgb = (200, 130, 0)
GREY: Rgb = (128, 128, 128)
#: The hues in order: series k of a plot takes ``SERIES[k % len(SERIES)]``.
SERIES: tuple[Rgb, ...] = (BLUE, VERMILION, GREEN, PURPLE, ORANGE, GREY)

#: Axes x, y, z (red, green, blue as in the 3D view); the roll error (about the camera's z)
#: takes z's hue, the cross-boresight error (x and y together) a hue of its own.
AXIS: tuple[Rgb, Rgb, Rgb] = (VERMILION, GREEN, BLUE)
CROSS: Rgb = PURPLE
ROLL: Rgb = BLUE

#: Star camera overlays.
IDENTIFIED: Rgb = GREEN
CENTROID: Rgb = ORANGE
UNMATCHED: Rgb = VERMILION
WINDOW: Rgba = (0, 114, 178, 150)
#: Text on rerun's label boxes (dark grey in its dark theme, mid grey in its light one): the
#: palette's hues read poorly on the mid grey, near-white reads on both.
LABEL: Rgb = (240, 240, 240)

#: Tracker states: modes and validity reasons (``startracker.reasons.Reason`` values).
MODE_COLOURS: dict[str, Rgb] = {"LIS": ORANGE, "TRACKING": GREEN}
REASON_COLOURS: dict[str, Rgb] = {
    "OK": GREEN,
    "TOO_FEW_STARS": ORANGE,
    "NO_MATCH": ORANGE,
    "RATE_TOO_HIGH": ORANGE,
    "SUN_IN_FOV": PURPLE,
    "EARTH_IN_FOV": PURPLE,
    "MOON_IN_FOV": PURPLE,
    "SATURATED": PURPLE,
    "BLANK_IMAGE": VERMILION,
    "BAD_IMAGE": VERMILION,
    "TRACKER_TIMEOUT": VERMILION,
    "TRACKER_CRASHED": VERMILION,
    "TRACKER_BAD_REPLY": VERMILION,
}

#: The backgrounds the palette is held to (rerun 0.41's dark view background; white).
DARK_BACKGROUND: Rgb = (13, 16, 17)
LIGHT_BACKGROUND: Rgb = (255, 255, 255)


def shade(c: Rgb, alpha: int = 110) -> Rgba:
    """The same hue, translucent: the truth under an estimate, a bound around an error."""
    return (c[0], c[1], c[2], alpha)


def hex_(c: Rgb | Rgba) -> str:
    """``#rrggbb`` (or ``#rrggbbaa``) for matplotlib."""
    return "#" + "".join(f"{int(v):02x}" for v in c)


def luminance(c) -> float:
    """Relative luminance (WCAG 2): linear sRGB weighted 0.2126 / 0.7152 / 0.0722."""

    def lin(v):
        v = v / 255.0
        return v / 12.92 if v <= 0.04045 else ((v + 0.055) / 1.055) ** 2.4

    r, g, b = (lin(float(v)) for v in c[:3])
    return 0.2126 * r + 0.7152 * g + 0.0722 * b


def contrast(a, b) -> float:
    """WCAG contrast ratio of two colours (1 to 21)."""
    la, lb = sorted((luminance(a), luminance(b)))
    return (lb + 0.05) / (la + 0.05)
