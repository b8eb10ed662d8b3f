"""Record the run summaries of the built-in scenarios and examples, and compare two recordings.

Issue #27, item 8 ("nothing else changes"): the engine's split must leave every number of every
run as it was. ``record`` runs each case of :data:`CASES` through the ``citlalli run ... --json``
command line and writes one JSON file per case; ``compare`` reads two such folders and lists
every field that differs (bit for bit: floats compared with ``==``), ignoring only the wall-clock
fields of :data:`WALL_CLOCK_FIELDS`.

Usage::

    python scripts/compare_summaries.py record /work/wt/engine-baseline   # at the old commit
    python scripts/compare_summaries.py record /tmp/engine-new            # at the new one
    python scripts/compare_summaries.py compare /work/wt/engine-baseline /tmp/engine-new
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

#: Summary fields measured on the wall clock: they differ from run to run.
WALL_CLOCK_FIELDS = ("real_time_factor", "wall_s", "round_trip_ms", "round_trips_ms")

BUILTIN = (
    "calibration",
    "eclipse-hold",
    "lis-to-tracking",
    "sun-blinding",
    "tumble-recovery",
    "wheel-failure",
)


def _cases() -> dict[str, list[str]]:
    """Each case's name and its ``citlalli run`` arguments."""
    cases: dict[str, list[str]] = {}
    for name in BUILTIN:
        cases[f"{name}.images"] = [name]
        cases[f"{name}.vector"] = [name, "--no-images"]
        cases[f"{name}.reference.vector"] = [
            name,
            *"--no-images --loop reference --duration-s 60".split(),
        ]
        cases[f"{name}.reference.images"] = [name, *"--loop reference --duration-s 20".split()]
        cases[f"{name}.dispersed.vector"] = [
            name,
            *"--no-images --dispersed --duration-s 60".split(),
        ]
    more = {
        "lis-to-tracking.windowed": "lis-to-tracking --readout windowed --duration-s 60",
        "lis-to-tracking.seed7.images": "lis-to-tracking --seed 7 --duration-s 60",
        "gyro-spike.images": "examples/gyro-spike.toml --duration-s 60",
        "gyro-spike.vector": "examples/gyro-spike.toml --no-images --duration-s 60",
        "gyro-spike.reference.vector": "examples/gyro-spike.toml --no-images --loop reference "
        "--duration-s 30",
        "estimator-plugin.vector": "examples/estimator-plugin.toml --no-images --duration-s 60",
        "controller-plugin.images": "examples/controller-plugin.toml --duration-s 20",
        "python-tracker.images": "examples/python-tracker.toml --duration-s 20",
        "magnetometer.vector": "examples/magnetometer.toml --no-images --duration-s 120",
    }
    cases |= {name: args.split() for name, args in more.items()}
    return cases


CASES = _cases()


def record(out: Path, only: list[str] | None = None) -> None:
    """Run every case (or those named in ``only``) and write ``out/<case>.json``."""
    out.mkdir(parents=True, exist_ok=True)
    root = Path(__file__).resolve().parents[1]
    for name, args in CASES.items():
        if only and name not in only:
            continue
        cmd = ["citlalli", "run", *args, "--json", "--out", ""]
        res = subprocess.run(cmd, cwd=root, capture_output=True, text=True)
        if res.returncode != 0:
            print(f"{name}: exit {res.returncode}\n{res.stderr[-2000:]}", file=sys.stderr)
            (out / f"{name}.error").write_text(res.stderr)
            continue
        (out / f"{name}.json").write_text(res.stdout)
        print(f"{name}: recorded", flush=True)


def _diff(a, b, path: str, out: list[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if path == "" and key in WALL_CLOCK_FIELDS:
                continue
            if key not in a or key not in b:
                out.append(f"{path}.{key}: only in {'new' if key not in a else 'old'}")
            else:
                _diff(a[key], b[key], f"{path}.{key}", out)
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _diff(x, y, f"{path}[{i}]", out)
    elif a != b:
        out.append(f"{path}: {a!r} -> {b!r}")


def compare(old: Path, new: Path) -> int:
    """Print each case's differences; return the number of cases that differ or are missing."""
    bad = 0
    for name in CASES:
        fa, fb = old / f"{name}.json", new / f"{name}.json"
        if not fa.exists() or not fb.exists():
            print(f"{name}: MISSING ({'old' if not fa.exists() else 'new'})")
            bad += 1
            continue
        diffs: list[str] = []
        _diff(json.loads(fa.read_text()), json.loads(fb.read_text()), "", diffs)
        if diffs:
            bad += 1
            print(f"{name}: {len(diffs)} fields differ")
            for d in diffs[:20]:
                print(f"    {d}")
        else:
            print(f"{name}: identical")
    print(f"{len(CASES) - bad} of {len(CASES)} cases identical")
    return bad


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("out", type=Path)
    r.add_argument("--only", nargs="*")
    c = sub.add_parser("compare")
    c.add_argument("old", type=Path)
    c.add_argument("new", type=Path)
    a = p.parse_args(argv)
    if a.cmd == "record":
        record(a.out, a.only)
        return 0
    return 1 if compare(a.old, a.new) else 0


if __name__ == "__main__":
    sys.exit(main())
