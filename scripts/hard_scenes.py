"""Every scene family, every strategy: one sweep per family and kind, then one
figure of the success rates with their 95 % intervals and one markdown table.

    python scripts/hard_scenes.py [--n 30] [--seed 8000] [--jobs 2] [--out out/families]
    python scripts/hard_scenes.py --report [--out out/families]

Each sweep is a normal ``vs-mujoco sweep --family F --kind K`` folder under ``--out`` (resumable:
a rerun skips finished scenes); ``families.png`` and ``families.md`` summarise them.
``--report`` runs nothing: it summarises the sweep folders already under ``--out`` (each with
its own n, e.g. sweeps run separately with ``vs-mujoco sweep --family``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from vs_mujoco.outputs.figures import STRATEGY_LABELS, success_figure
from vs_mujoco.studies.sweep import run_sweep

SWEEPS = (("easy", "spheres"), ("fov", "spheres"), ("occlusion", "spheres"),
          ("rotation", "spheres"), ("rotation", "circles"))


def table(summaries: list[dict]) -> str:
    lines = ["| family | strategy | success (95 % interval) | failures by cause | median time "
             "to converge | median final pose error |", "|---|---|---|---|---|---|"]
    for s in summaries:
        for label, r in s["runs"].items():
            lo, hi = r["success_interval_95"]
            causes = ", ".join(f"{k} {v}" for k, v in sorted(r["failures"].items())) or "-"
            t, pe = r["median_time_to_converge_s"], r["median_pose_error_m"]
            lines.append(f"| {s['family']} {s['kind']} | {STRATEGY_LABELS[label]} | "
                         f"{r['success']}/{r['scenes']} ({100 * lo:.0f}-{100 * hi:.0f} %) | "
                         f"{causes} | {'-' if t is None else f'{t:.2f} s'} | "
                         f"{'-' if pe is None else f'{1000 * pe:.1f} mm'} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=30, help="scenes per family and kind")
    ap.add_argument("--seed", type=int, default=8000, help="first seed")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default="out/families")
    ap.add_argument("--report", action="store_true",
                    help="only summarise the finished sweep folders under --out")
    a = ap.parse_args()
    out = Path(a.out)
    ours = {f"{f}_{k}" for f, k in SWEEPS} | {"families.png", "families.md", "families.json",
                                              "execution_check"}  # scripts/execution_check.py
    if out.is_file() or (out.is_dir() and any(p.name not in ours for p in out.iterdir())):
        print(f"error: {out} holds files this script did not write; choose another --out",
              file=sys.stderr)
        return 2
    if a.report:
        summaries = [json.loads((out / f"{f}_{k}" / "summary.json").read_text())
                     for f, k in SWEEPS if (out / f"{f}_{k}" / "summary.json").is_file()]
        if not summaries:
            print(f"error: no finished sweep (summary.json) under {out}", file=sys.stderr)
            return 2
        return _write(summaries, out)
    out.mkdir(parents=True, exist_ok=True)
    from vs_mujoco.servo.signals import Interrupted, handling_signals

    summaries = []
    try:
        with handling_signals():  # SIGINT/SIGTERM stop the workers too; finished runs stay
            for family, kind in SWEEPS:
                t0 = time.perf_counter()
                s = run_sweep(kind, a.n, a.seed, out / f"{family}_{kind}", jobs=a.jobs,
                              family=family, progress=False)
                summaries.append(s)
                print(f"{family} {kind} ({time.perf_counter() - t0:.0f} s): " + ", ".join(
                    f"{label} {r['success']}/{r['scenes']}" for label, r in s["runs"].items()),
                    flush=True)
    except (Interrupted, KeyboardInterrupt) as e:
        print(f"interrupted ({e}): the finished runs are kept in {out}; run the same command "
              "again to resume", file=sys.stderr)
        return e.exit_code if isinstance(e, Interrupted) else 130
    return _write(summaries, out)


def _write(summaries: list[dict], out: Path) -> int:
    success_figure(summaries, out / "families.png")
    md = table(summaries)
    (out / "families.md").write_text(md + "\n")
    (out / "families.json").write_text(json.dumps(summaries, indent=1) + "\n")
    print(md)
    print(f"wrote {out}/families.png, families.md, families.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
