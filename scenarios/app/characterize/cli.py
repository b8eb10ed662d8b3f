"""``citlalli characterize [SCENARIO] [--tracker SPEC]... --out DIR [-n N] [--quick]
[--workers K | --scheduler tcp://HOST:PORT]``: a star tracker measured like a datasheet
(docs/characterize.md).

Bad input (an unknown tracker, ``-n 0``, an unwritable ``--out``, a scheduler that does not
answer) stops before any work with
one line and exit status 2 (:func:`citlalli.scenarios.app.cli.main`). Ctrl-C stops between draws;
the report of what was done is written, and the command exits with 130.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time

from citlalli.scenarios.app.cli_args import integer


def add_parser(sub, func) -> None:
    p = sub.add_parser(
        "characterize",
        help="measure star trackers like a datasheet: sky coverage, rate envelope, handoffs",
    )
    p.add_argument("scenario", nargs="?", default="lis-to-tracking",
                   help="camera, orbit and estimator (a built-in name or a TOML file)")  # fmt: skip
    p.add_argument(
        "--tracker",
        action="append",
        metavar="SPEC",
        help='builtin, a registered name (tetra3rs), "pkg.module:Class", or a scenario TOML '
        "whose [star_tracker] is taken; repeat to compare (default: builtin)",
    )
    p.add_argument("--out", required=True, help="folder for report.md, report.json, PNGs")
    p.add_argument("-n", type=integer(1, 1_000_000), help="sky-coverage draws (2000; quick 300)")
    p.add_argument("--quick", action="store_true", help="fewer draws and flights (minutes)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=integer(1, 256), default=1,
                       help="local processes for the closed-loop flights")  # fmt: skip
    where.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                       help="fly the closed-loop flights on a Dask cluster")  # fmt: skip
    p.add_argument("--no-recordings", action="store_true",
                   help="skip the rerun recordings of the handoff flights")  # fmt: skip
    p.set_defaults(func=func)


def characterize_command(args: argparse.Namespace) -> int:
    from citlalli.scenarios.app.characterize import flights as F
    from citlalli.scenarios.app.characterize.campaign import (
        Campaign,
        CharacterizeConfig,
        characterize,
        check_inputs,
    )
    from citlalli.scenarios.app.characterize.report import write_report

    trackers = [F.parse_tracker_spec(s) for s in (args.tracker or ["builtin"])]
    check_inputs(args.n, args.out)
    names = [t.name for t in trackers]
    for k, t in enumerate(trackers):  # two specs of one name: number them
        if names.count(t.name) > 1:
            trackers[k] = F.replace(t, name=f"{t.name}-{k + 1}")
    sc = F.load_scenario(args.scenario)
    client = None
    if args.scheduler:
        from citlalli.scenarios.app.cluster import connect

        client = connect(args.scheduler)
    if args.quick:
        cfg = CharacterizeConfig.quick(args.n)
    else:
        cfg = CharacterizeConfig() if args.n is None else CharacterizeConfig(n_sky=args.n)
    command = "citlalli " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    c = Campaign(sc, trackers, cfg)
    print(f"citlalli characterize: {sc.name}, trackers {', '.join(t.name for t in trackers)}"
          f"{' (quick)' if args.quick else ''}")  # fmt: skip
    t0 = time.perf_counter()
    rec_dir = ""
    if not args.no_recordings:
        from pathlib import Path

        Path(args.out, "recordings").mkdir(parents=True, exist_ok=True)
        rec_dir = str(Path(args.out, "recordings").resolve())
    try:
        characterize(c, workers=args.workers, recordings=rec_dir, client=client)
    except KeyboardInterrupt as exc:
        c.interrupted = "interrupted (SIGINT)"
        write_report(c, args.out, command)
        exc.add_note(f"the report of the sections done is in {args.out}/report.md")
        raise
    finally:
        if client is not None:
            client.close()
    rep = write_report(c, args.out, command)
    print(f"  total {time.perf_counter() - t0:.0f} s; report: {args.out}/report.md, "
          f"{args.out}/report.json")  # fmt: skip
    from citlalli.scenarios.app.characterize.report import datasheet

    print("\n".join(datasheet(rep)))
    return 0
