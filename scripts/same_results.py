"""Compare two output folders of vs-mujoco runs, sweeps or compares, timings aside.

    python scripts/same_results.py OUT_A OUT_B [--atol 1e-12] [--summary]

Every ``result.json`` under OUT_A is compared with the file at the same relative path under
OUT_B: every key equal (numbers to ``--atol``) except the wall-clock timings, the version and
the scene file's absolute path; every ``trajectory.npz`` array to ``--atol``; every
``sweep.csv`` row equal apart from its timing columns. Prints one line per difference and a
count; exits 1 if anything differs or a file is missing on one side. ``--summary`` also prints,
per run, its status, frames, simulated time and final image error on both sides, and the
largest difference of the measured features (``trajectory.npz``, px) where the two runs have
as many frames.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

#: keys that measure the machine, not the run
TIMING_KEYS = {"wall_time_s", "loop_wall_time_s", "loop_rate_hz", "stage_ms_per_frame",
               "planning_time_s", "loop_wall_s", "version", "scene_file", "generation_time_s",
               "renderer"}


def _same(a: object, b: object, atol: float, where: str, out: list[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k in TIMING_KEYS:
                continue
            if k not in a or k not in b:
                out.append(f"{where}.{k}: only in {'B' if k not in a else 'A'}")
                continue
            _same(a[k], b[k], atol, f"{where}.{k}", out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{where}: lengths {len(a)} != {len(b)}")
            return
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, atol, f"{where}[{i}]", out)
    elif isinstance(a, int | float) and isinstance(b, int | float) and not isinstance(a, bool):
        if not (math.isclose(a, b, rel_tol=0, abs_tol=atol) or (a != a and b != b)):
            out.append(f"{where}: {a!r} != {b!r}")
    elif a != b:
        out.append(f"{where}: {a!r} != {b!r}")


def compare(a: Path, b: Path, atol: float) -> list[str]:
    """The differences between the output trees ``a`` and ``b`` (empty: the same runs)."""
    out: list[str] = []
    for fa in sorted(a.rglob("result.json")):
        fb = b / fa.relative_to(a)
        if not fb.is_file():
            out.append(f"{fb}: missing")
            continue
        _same(json.loads(fa.read_text()), json.loads(fb.read_text()), atol,
              str(fa.relative_to(a)), out)
    for fa in sorted(a.rglob("trajectory.npz")):
        fb = b / fa.relative_to(a)
        if not fb.is_file():
            out.append(f"{fb}: missing")
            continue
        za, zb = np.load(fa), np.load(fb)
        for k in sorted(set(za.files) | set(zb.files)):
            if k not in za.files or k not in zb.files:
                out.append(f"{fa.relative_to(a)}[{k}]: only on one side")
            elif za[k].dtype.kind in "fc":
                if za[k].shape != zb[k].shape or not np.allclose(za[k], zb[k], rtol=0,
                                                                 atol=atol, equal_nan=True):
                    out.append(f"{fa.relative_to(a)}[{k}]: arrays differ")
            elif not np.array_equal(za[k], zb[k]):
                out.append(f"{fa.relative_to(a)}[{k}]: arrays differ")
    for fa in sorted(a.rglob("sweep.csv")):
        fb = b / fa.relative_to(a)
        if not fb.is_file():
            out.append(f"{fb}: missing")
            continue
        ra, rb = (list(csv.DictReader(f.open())) for f in (fa, fb))
        if len(ra) != len(rb):
            out.append(f"{fa.relative_to(a)}: {len(ra)} rows != {len(rb)}")
        for i, (x, y) in enumerate(zip(ra, rb, strict=False)):
            for k in x:
                if k not in TIMING_KEYS and x[k] != y.get(k):
                    out.append(f"{fa.relative_to(a)} row {i} {k}: {x[k]} != {y.get(k)}")
    return out


#: the numbers of a run that ``--summary`` prints side by side
SUMMARY_KEYS = ("status", "frames", "simulated_time_s", "final_error_px")


def summary(a: Path, b: Path) -> list[str]:
    """One line per ``result.json`` under ``a``: its :data:`SUMMARY_KEYS` under ``a`` and
    ``b``, and the largest difference [px] of the measured features frame by frame."""
    out = []
    for fa in sorted(a.rglob("result.json")):
        rel = fa.relative_to(a)
        fb = b / rel
        if not fb.is_file():
            continue
        ra, rb = json.loads(fa.read_text()), json.loads(fb.read_text())
        cells = [f"{k} {ra.get(k)!r} / {rb.get(k)!r}" for k in SUMMARY_KEYS]
        ta, tb = fa.with_name("trajectory.npz"), fb.with_name("trajectory.npz")
        if ta.is_file() and tb.is_file():
            xa = np.load(ta)["features_measured_px"]
            xb = np.load(tb)["features_measured_px"]
            if xa.shape == xb.shape and xa.size:
                cells.append(f"features {float(np.nanmax(np.abs(xa - xb))):.3g} px apart at most")
        out.append(f"{rel.parent}: " + "; ".join(cells))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--atol", type=float, default=1e-12)
    ap.add_argument("--summary", action="store_true", help="also print each run's status, "
                    "frames, time and final error on both sides")
    args = ap.parse_args()
    if args.summary:
        for line in summary(args.a, args.b):
            print(line)
    diffs = compare(args.a, args.b, args.atol)
    for d in diffs:
        print(d)
    n = sum(1 for _ in args.a.rglob("result.json"))
    print(f"{n} result.json files compared: {len(diffs)} differences")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
