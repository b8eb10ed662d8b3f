"""The built-in scenarios' figures as the docs quote them: one command, one table.

    python scripts/scenario_figures.py                  # every built-in scenario, images and not
    python scripts/scenario_figures.py --no-images-only lis-to-tracking eclipse-hold
    python scripts/scenario_figures.py --json figures.json

Flies each scenario through ``citlalli run NAME --json --out ''`` (the CLI a user runs, at the
scenario's own seed and duration), with rendered frames and with the vector-level tracker
(``--no-images``), and prints a Markdown table headed by the date, the machine, the commit and
the command, so that a figure in ``docs/`` can name where it came from. The real-time factors
it prints are single runs on a machine that may be busy: the speed figures come from
``citlalli bench run``, not from here.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import subprocess
import sys

COLUMNS = (
    ("scenario", "scenario"),
    ("frames", "frames"),
    ("first fix s", "time_to_first_fix_s"),
    ("handoffs (LIS->trk / back)", "handoffs"),
    ("tracking %", "tracking_fraction"),
    ('knowledge cross / roll RMS "', "knowledge"),
    ('max "', "knowledge_max_arcsec"),
    ("NEES (3)", "nees_mean"),
    ("pointing RMS deg", "pointing_rms_deg"),
    ("frames not OK", "reasons"),
)


def builtin_scenarios() -> list[str]:
    """The names ``citlalli list`` prints, in its order."""
    out = subprocess.run(["citlalli", "list"], check=True, capture_output=True, text=True).stdout
    return [line.split()[0] for line in out.splitlines() if line.strip()]


def fly(name: str, images: bool) -> dict:
    """One ``citlalli run`` of a built-in scenario; its JSON summary."""
    cmd = ["citlalli", "run", name, "--json", "--out", ""]
    if not images:
        cmd.append("--no-images")
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode not in (0, 1):
        raise SystemExit(f"{' '.join(cmd)}: exit {done.returncode}: {done.stderr.strip()}")
    return json.loads(done.stdout)


def cell(summary: dict, key: str) -> str:
    """One table cell of a run summary."""

    def num(x, fmt):
        return "-" if x is None else format(x, fmt)

    if key == "scenario":
        return f"`{summary['scenario']}`" + ("" if summary["images"] else " `--no-images`")
    if key == "handoffs":
        return f"{summary['handoffs_lis_to_tracking']} / {summary['handoffs_tracking_to_lis']}"
    if key == "tracking_fraction":
        return num(100 * summary["tracking_fraction"], ".1f")
    if key == "knowledge":
        return (
            f"{num(summary['knowledge_rms_cross_arcsec'], '.1f')} / "
            f"{num(summary['knowledge_rms_roll_arcsec'], '.1f')}"
        )
    if key == "reasons":
        bad = {k: v for k, v in summary["reasons"].items() if k != "OK"}
        return ", ".join(f"{k} {v}" for k, v in sorted(bad.items())) or "none"
    fmt = {
        "time_to_first_fix_s": ".2f",
        "knowledge_max_arcsec": ".0f",
        "nees_mean": ".2f",
        "pointing_rms_deg": ".3f",
        "frames": "d",
    }[key]
    return num(summary[key], fmt)


def header(argv: list[str]) -> str:
    commit = (
        subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True
        ).stdout.strip()
        or "unknown"
    )
    return (
        f"{dt.date.today().isoformat()}, {platform.machine()} {os.cpu_count()} cores, "
        f"commit {commit}, `python scripts/scenario_figures.py{''.join(' ' + a for a in argv)}`"
    )


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", help="built-in names (default: all)")
    ap.add_argument("--no-images-only", action="store_true", help="skip the rendered runs")
    ap.add_argument("--json", help="also write every summary to this file")
    args = ap.parse_args(argv)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    names = args.scenarios or builtin_scenarios()
    rows = []
    for name in names:
        for images in (False,) if args.no_images_only else (True, False):
            summary = fly(name, images)
            rows.append(summary)
            print(f"  {name} images={images}: done", file=sys.stderr)
    print(header(argv) + "\n")
    print("| " + " | ".join(title for title, _ in COLUMNS) + " |")
    print("|" + "---|" * len(COLUMNS))
    for summary in rows:
        print("| " + " | ".join(cell(summary, key) for _, key in COLUMNS) + " |")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
