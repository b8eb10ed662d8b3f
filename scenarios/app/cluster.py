"""A Dask distributed cluster for the campaigns that spread over one.

``citlalli montecarlo --scheduler`` and ``citlalli characterize --scheduler`` connect here: an
address is checked (:data:`SCHEDULER_SCHEMES`, a tcp port that answers) before any work and a
bad one is a :class:`~citlalli.errors.ConfigError` naming ``--scheduler``
(:func:`connect`); a scheduler lost mid-campaign is told apart from a failing task
(:func:`scheduler_lost`, :class:`SchedulerLost`); and distributed's logging of lost
connections is kept quiet while a campaign runs (:class:`quiet_dask`). Dask is the ``cluster``
extra (``pip install "citlalli[cluster]"``); nothing here imports it until a client is made.
"""

from __future__ import annotations

from citlalli.errors import ConfigError

SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx", "inproc")


def connect(scheduler: str):
    """A Dask client for ``scheduler``, or a ConfigError naming what is wrong with it."""
    scheme, sep, rest = scheduler.partition("://")
    if not sep or scheme not in SCHEDULER_SCHEMES or not rest or any(c.isspace() for c in rest):
        raise ConfigError(
            "--scheduler", scheduler,
            "a Dask scheduler address SCHEME://HOST:PORT, SCHEME one of "
            + ", ".join(SCHEDULER_SCHEMES),
        )  # fmt: skip
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError(
            "--scheduler", scheduler, 'Dask installed: pip install "citlalli[cluster]"'
        ) from None
    if scheme == "tcp":  # a refused connection is known at once (Dask would retry for 10 s)
        import socket

        host, _, port = rest.rpartition(":")
        try:
            socket.create_connection((host.strip("[]"), int(port)), timeout=5).close()
        except (OSError, ValueError) as exc:
            raise ConfigError(
                "--scheduler", scheduler, f"a running Dask scheduler (could not connect: {exc})"
            ) from None
    try:
        return Client(scheduler, timeout=10)
    except Exception as exc:  # OSError, TimeoutError, ValueError from the comm layer
        raise ConfigError(
            "--scheduler", scheduler, f"a running Dask scheduler (could not connect: {exc})"
        ) from None


class SchedulerLost(OSError):
    """The Dask scheduler went away during a campaign (its finished runs are kept)."""


def scheduler_lost(client, scheduler: str) -> bool:
    """Whether ``client`` can no longer reach its scheduler: the client says so, or a tcp
    scheduler's port refuses a connection."""
    if getattr(client, "status", "running") != "running":
        return True
    scheme, _, rest = scheduler.partition("://")
    if scheme == "tcp":
        import socket

        host, _, port = rest.rpartition(":")
        try:
            socket.create_connection((host.strip("[]"), int(port)), timeout=2).close()
        except (OSError, ValueError):
            return True
    return False


class quiet_dask:
    """distributed logs every lost connection with its traceback (~35-60 lines when the
    scheduler dies); the campaign says it in one line instead. Logging is disabled for the
    campaign (citlalli itself prints, it does not log) and enabled after (not after a lost
    scheduler: closing the client logs its failed reconnects, and the process is ending)."""

    def __enter__(self):
        import logging

        self._was = logging.root.manager.disable
        logging.disable(logging.CRITICAL)
        return self

    def __exit__(self, kind, value, tb):
        import logging

        if kind is not SchedulerLost:
            logging.disable(self._was)
        return False


def results_on_cluster(client, fn, calls, work: str, in_order: bool = True):
    """``fn(*args)`` for each ``args`` of ``calls`` as Dask tasks (all submitted at once),
    their results in the order of ``calls`` (or as they finish, ``in_order=False``).

    A lost scheduler is one :class:`SchedulerLost` naming it and the ``work`` it cut short (a
    campaign, a characterization); any other error, an interrupt, or the caller closing the
    generator cancels the tasks that have not run. Logging is quiet meanwhile
    (:class:`quiet_dask`)."""
    with quiet_dask():
        futures = [client.submit(fn, *args, pure=False) for args in calls]
        try:
            if in_order:
                done = iter(futures)
            else:
                from distributed import as_completed

                done = as_completed(futures)
            for fut in done:
                yield fut.result()
        except Exception as exc:
            addr = str(getattr(client.scheduler, "address", None) or "?")
            if scheduler_lost(client, addr):
                raise SchedulerLost(
                    f"the Dask scheduler at {addr} was lost mid-{work} ({type(exc).__name__})"
                ) from None
            client.cancel(futures)
            raise
        except BaseException:
            client.cancel(futures)
            raise
