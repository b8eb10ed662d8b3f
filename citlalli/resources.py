"""Memory a piece of work needs, checked against what the machine has before it starts: a
request that cannot fit is refused in one line naming the estimate, instead of running for a
minute and being killed by the kernel."""

from __future__ import annotations

from citlalli.errors import ConfigError


def available_memory_bytes() -> float | None:
    """``MemAvailable`` of ``/proc/meminfo`` (bytes), or None where there is none."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        return None
    return None


def check_memory(field: str, value, need_bytes: float, what: str, advice: str) -> None:
    """Raise :class:`ConfigError` if ``need_bytes`` is more than 90 % of the memory available.

    ``what`` says what needs it (e.g. ``"this 16384 x 16384 frame"``), ``advice`` what to change.
    """
    have = available_memory_bytes()
    if have is not None and need_bytes > 0.9 * have:
        raise ConfigError(
            field,
            value,
            f"work that fits in memory: {what} needs about {need_bytes / 1e9:.1f} GB, "
            f"{have / 1e9:.1f} GB are available ({advice})",
        )
