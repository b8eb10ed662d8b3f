"""Why a frame gave (or did not give) an attitude. Every tracker output carries one."""

from __future__ import annotations

import enum


class Reason(enum.Enum):
    OK = "OK"
    TOO_FEW_STARS = "TOO_FEW_STARS"
    NO_MATCH = "NO_MATCH"
    SUN_IN_FOV = "SUN_IN_FOV"
    EARTH_IN_FOV = "EARTH_IN_FOV"
    MOON_IN_FOV = "MOON_IN_FOV"
    RATE_TOO_HIGH = "RATE_TOO_HIGH"
    SATURATED = "SATURATED"
    BLANK_IMAGE = "BLANK_IMAGE"
    BAD_IMAGE = "BAD_IMAGE"
    # An out-of-process tracker (citlalli.startracker.external) did not answer a frame:
    TRACKER_TIMEOUT = "TRACKER_TIMEOUT"  # no reply within the timeout
    TRACKER_CRASHED = "TRACKER_CRASHED"  # the program exited or closed the connection
    TRACKER_BAD_REPLY = "TRACKER_BAD_REPLY"  # a reply that breaks the wire protocol
