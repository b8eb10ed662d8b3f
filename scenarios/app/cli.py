"""The ``citlalli`` command line.

``citlalli run [SCENARIO]``  a closed-loop scenario (default lis-to-tracking), with a recording
``citlalli list``            the built-in scenarios
``citlalli montecarlo SCENARIO -n N --out DIR``  a campaign of dispersed runs (local or Dask)
``citlalli demo``            dynamics demo (tumbling CubeSat, all disturbances, gyro)
``citlalli render``          render a star-camera frame for a pointing (the seed CITLALLI's inputs)
``citlalli solve IMAGE``     RA, Dec, roll of a star image (lost in space)
``citlalli camera fit|compare``  a camera fitted from its sky photos; a photo against its twin
``citlalli db build``        build the lost-in-space pattern database
``citlalli bench dynamics|render|lis|id|run|mc|all``  performance figures
``citlalli characterize [SCENARIO] --tracker SPEC --out DIR``  a star tracker's datasheet
"""

from __future__ import annotations

import argparse
import os
import signal
import sys

from citlalli.errors import (
    ConfigError,
    PluginError,
    clear_pending_interrupt,
    interrupt_in,
    note_interrupt,
)
from citlalli.jsonio import dumps
from citlalli.scenarios.app.cli_args import Parser, duration_s, integer, seed


def _cmd_demo(args: argparse.Namespace) -> int:
    from citlalli.scenarios.app.demo import run_dynamics_demo

    s = run_dynamics_demo(duration_s=args.duration_s, seed=args.seed)
    if args.json:
        print(dumps(s.to_dict(), indent=2))
        return 0
    rows = [
        ("simulated", f"{s.duration_s:.0f} s at {s.real_time_factor:.0f}x real time"),
        ("body rate", f"{s.initial_rate_deg_s:.3f} -> {s.final_rate_deg_s:.3f} deg/s"),
        ("|dH| total (MuJoCo)", f"{s.momentum_change_n_m_s:.3e} N m s"),
        ("|sum tau dt| (disturbances)", f"{s.disturbance_impulse_n_m_s:.3e} N m s"),
        ("bookkeeping error", f"{s.momentum_bookkeeping_error_rel:.1e} (relative)"),
    ]
    rows += [(f"peak {k}", f"{v:.2e} N m") for k, v in s.max_disturbance_torque_n_m.items()]
    rows += [
        ("time in Earth shadow", f"{100 * s.eclipse_fraction:.1f} %"),
        ("gyro per-sample error RMS", f"{s.gyro_rms_error_deg_per_h:.2f} deg/h (ARW per sample)"),
        ("gyro bias now (truth)", f"{s.gyro_bias_deg_per_h:.2f} deg/h"),
    ]
    print("citlalli dynamics demo: 3U CubeSat, 500 km SSO, tumbling, all disturbances, STIM210")
    for name, value in rows:
        print(f"  {name:<30} {value}")
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    from citlalli.scenarios.app.render_cli import render_command

    return render_command(args)


def _cmd_run(args: argparse.Namespace) -> int:
    from citlalli.scenarios.app.run_cli import run_command

    return run_command(args)


def _cmd_montecarlo(args: argparse.Namespace) -> int:
    from citlalli.scenarios.app.run_cli import montecarlo_command

    return montecarlo_command(args)


def _cmd_list(args: argparse.Namespace) -> int:
    from citlalli.scenarios.app.run_cli import list_command

    return list_command(args)


def _cmd_solve(args: argparse.Namespace) -> int:
    from citlalli.scenarios.app.solve_cli import solve_command

    return solve_command(args)


def _cmd_camera(args: argparse.Namespace) -> int:
    from citlalli.scenarios.app.camera_cli import camera_command

    return camera_command(args)


def _cmd_characterize(args: argparse.Namespace) -> int:
    from citlalli.scenarios.app.characterize.cli import characterize_command

    return characterize_command(args)


def _cmd_db(args: argparse.Namespace) -> int:
    from citlalli.scenarios.app.solve_cli import db_command

    return db_command(args)


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.plot:  # checked before minutes of benchmarking
        folder = os.path.dirname(os.path.abspath(args.plot))
        if not args.plot.endswith(".png") or not os.access(folder, os.W_OK):
            raise ConfigError("--plot", args.plot, "a .png path in an existing, writable folder")
    if args.what in ("dynamics", "all"):
        from citlalli.scenarios.app.bench.dynamics import bench_dynamics, print_dynamics

        print_dynamics(bench_dynamics(args.duration_s))
    if args.what in ("render", "all"):
        from citlalli.scenarios.app.bench.render import bench_render, print_render

        print_render(bench_render(args.preset, args.frames))
    if args.what in ("lis", "all"):
        from citlalli.scenarios.app.bench.lis import bench_lis, print_lis

        print_lis(*bench_lis(args.cases))
    if args.what in ("run", "all"):
        from citlalli.scenarios.app.bench.basilisk import bench_basilisk, print_basilisk
        from citlalli.scenarios.app.bench.run import bench_run, print_run

        if args.vs_basilisk:  # first: a missing Basilisk is known before minutes of work
            bsk = bench_basilisk(args.vs_basilisk)
        run = bench_run(min(args.duration_s, 120.0))
        print_run(run)
        if args.vs_basilisk:
            print_basilisk(bsk)
    if args.what in ("id", "all"):
        from citlalli.scenarios.app.bench.identification import bench_id, print_id

        print_id(*bench_id(args.cases if args.what == "id" else 100, plot=args.plot))
    if args.what in ("mc", "all"):
        from citlalli.scenarios.app.bench.montecarlo import bench_montecarlo, print_montecarlo

        print_montecarlo(bench_montecarlo())
    if args.what in ("plugins", "all"):
        from citlalli.scenarios.app.bench.plugins import bench_plugins, print_plugins

        print_plugins(bench_plugins())
    if args.what in ("camera", "all"):
        from citlalli.scenarios.app.bench.camera import bench_camera, print_camera

        print_camera(bench_camera())
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="citlalli",
        description="Spacecraft attitude simulator with a star tracker in the loop.",
    )
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="dynamics demo: a tumbling CubeSat with every disturbance on")
    d.add_argument("--duration-s", type=duration_s, default=600.0)
    d.add_argument("--seed", type=seed, default=1)
    d.add_argument("--json", action="store_true", help="print one JSON object")
    d.set_defaults(func=_cmd_demo)

    from citlalli.scenarios.app.render_cli import add_render_parser
    from citlalli.scenarios.app.run_cli import add_parsers as add_run_parsers
    from citlalli.scenarios.app.solve_cli import add_parsers as add_solve_parsers

    add_run_parsers(sub, _cmd_run, _cmd_list, _cmd_montecarlo)
    add_render_parser(sub, _cmd_render)
    add_solve_parsers(sub, _cmd_solve, _cmd_db)
    from citlalli.scenarios.app.camera_cli import add_parsers as add_camera_parsers

    add_camera_parsers(sub, _cmd_camera)
    from citlalli.scenarios.app.geometry_cli import add_parser, geometry_command

    add_parser(sub, geometry_command)
    from citlalli.scenarios.app.characterize.cli import add_parser as add_characterize_parser

    add_characterize_parser(sub, _cmd_characterize)

    b = sub.add_parser("bench", help="print performance figures")
    b.add_argument(
        "what",
        choices=["dynamics", "render", "lis", "id", "run", "mc", "plugins", "camera", "all"],
        help="which benchmark",
    )
    b.add_argument(
        "--cases", type=integer(1, 100_000), default=500, help="centroid sets per condition (lis)"
    )
    b.add_argument("--duration-s", type=duration_s, default=600.0, help="simulated time (dynamics)")
    b.add_argument("--preset", default="narrow-10deg", help="star camera (render)")
    b.add_argument(
        "--frames", type=integer(1, 100_000), default=100, help="frames to time (render)"
    )
    b.add_argument("--plot", help="PNG file for the identification benchmark (id)")
    b.add_argument(
        "--vs-basilisk",
        metavar="SCRIPT",
        help="run: also time Basilisk's scenarioAttitudeFeedbackRW.py (its path) in this process "
        'and print the ratio (pip install "citlalli[basilisk]")',
    )
    b.set_defaults(func=_cmd_bench)
    return p


class Terminated(BaseException):
    """The process was asked to stop by a signal (SIGTERM, SIGHUP): raised by the handler
    :func:`main` installs, so that every ``finally`` and ``except BaseException`` runs."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _raise_terminated(signum, frame) -> None:
    raise note_interrupt(Terminated(signum))


def _raise_interrupt(signum, frame) -> None:
    raise note_interrupt(KeyboardInterrupt())


#: Exit statuses (docs/reliability.md).
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_SIGINT = 0, 1, 2, 128 + signal.SIGINT


def _message(exc: BaseException) -> str:
    notes = getattr(exc, "__notes__", ())
    return "; ".join([str(exc) or type(exc).__name__, *notes])


def _kept(exc: BaseException) -> str:
    notes = getattr(exc, "__notes__", ())
    return "; ".join(notes) or "nothing unfinished was written"


#: ``citlalli solve`` options that take a value.
_SOLVE_VALUED = ("--fov-deg", "--algorithm", "--mag-limit", "--catalog")
#: Up to this many images, ``citlalli solve`` runs its kernels as Python (:mod:`citlalli.jit`).
SOLVE_PYTHON_MAX_IMAGES = 4


def few_images_solve(argv: list[str]) -> bool:
    """Whether the command is ``citlalli solve`` of at most :data:`SOLVE_PYTHON_MAX_IMAGES`
    images, which then runs its kernels as Python. Importing numba and loading the cached
    kernels costs ~0.7 s a process; a solve's Python costs ~0.05 s more than its compiled
    code (measured on the reference photos: one image 0.35 s in all against 1.3 s, three
    0.5 s against 1.1 s). Larger batches compile (and the first one compiles for ~15 s).

    >>> few_images_solve(["solve", "a.png", "--fov-deg", "10"]), few_images_solve(["run"])
    (True, False)
    >>> few_images_solve(["solve", "--fov-deg=10", "a.png", "--json"])
    True
    >>> few_images_solve(["solve", *"abcde"])
    False
    """
    if not argv or argv[0] != "solve":
        return False
    images, skip = 0, False
    for tok in argv[1:]:
        if skip:
            skip = False
        elif tok in _SOLVE_VALUED:
            skip = True
        elif not tok.startswith("-"):
            images += 1
    return 0 < images <= SOLVE_PYTHON_MAX_IMAGES


def main(argv: list[str] | None = None) -> int:
    """The command line; returns the exit status.

    0: done; 1: done, but the result is a failure (no solution, failed runs); 2: bad input
    (a one-line error naming the file or argument, the field and what is allowed); 128 + N:
    stopped by signal N (130 for Ctrl-C, 143 for SIGTERM), after discarding or keeping work
    as docs/reliability.md says.
    """
    # One BLAS thread per simulation process: with two, small matrix work is ~35x slower here.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    if (
        "citlalli.jit" not in sys.modules  # a fresh process: nothing compiled or loaded yet
        and "CITLALLI_JIT" not in os.environ
        and few_images_solve(sys.argv[1:] if argv is None else argv)
    ):
        from citlalli import jit

        jit.ENABLED = False  # this process only (not the environment its children inherit)
    previous = {
        sig: signal.signal(sig, _raise_terminated) for sig in (signal.SIGTERM, signal.SIGHUP)
    }
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # not when ignored
        previous[signal.SIGINT] = signal.signal(signal.SIGINT, _raise_interrupt)
    try:
        try:
            args = build_parser().parse_args(argv)
        except SystemExit as exc:  # --help (0) or a bad argument (2, one line printed)
            return int(exc.code or 0)
        try:
            return int(args.func(args) or 0)
        except Exception as exc:  # an interrupt that compiled code wrapped is an interrupt
            stop = interrupt_in(exc)
            if stop is None:
                raise
            stop.__notes__ = [*getattr(stop, "__notes__", ()), *getattr(exc, "__notes__", ())]
            raise stop from None
    except (ConfigError, PluginError) as exc:
        print(f"citlalli: error: {_message(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:  # an output the system refuses (permissions, a file for a folder, ...)
        print(f"citlalli: error: {_message(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        print(f"\ncitlalli: interrupted (SIGINT); {_kept(exc)}", file=sys.stderr)
        return EXIT_SIGINT
    except Terminated as exc:
        name = signal.Signals(exc.signum).name
        print(f"citlalli: stopped by {name}; {_kept(exc)}", file=sys.stderr)
        return 128 + exc.signum
    except MemoryError:
        print("citlalli: error: out of memory", file=sys.stderr)
        return EXIT_FAILED
    finally:
        clear_pending_interrupt()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    sys.exit(main())
