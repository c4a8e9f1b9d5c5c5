"""A reliability probe, as a user would run it: every hazard through the real CLI (subprocesses),
with what it did to the user's files, the exit status, the run's status and whether a
traceback or a hidden temporary folder was left. Prints a markdown table.

    python scripts/reliability_probe.py [--keep DIR]

Also measures, on finished runs, the largest joint-command acceleration over the Panda's
limit (command change / real time between the commands, every frame, stops included) and
the last recorded command.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "scenes"
CLI = [sys.executable, "-m", "vs_mujoco.cli"]
ENV = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def tree(p: Path) -> dict:
    return {str(f.relative_to(p)): f.read_bytes() for f in sorted(p.rglob("*")) if f.is_file()
            and not any(part.startswith(".") for part in f.relative_to(p).parts)}


def hidden(p: Path) -> list[str]:
    return sorted(str(f.relative_to(p)) for f in p.rglob(".*"))


def cli(args, cwd, timeout=600):
    t0 = time.perf_counter()
    r = subprocess.run([*CLI, *args], cwd=cwd, env=ENV, capture_output=True, text=True,
                       timeout=timeout)
    return r.returncode, r.stdout, r.stderr, time.perf_counter() - t0


def status_of(out: Path) -> str:
    try:
        return json.loads((out / "result.json").read_text())["status"]
    except (OSError, ValueError, KeyError):
        return "-"


def first_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    return (lines[-1] if lines else "")[:150]


ROWS: list[tuple] = []


def row(item, what, code, status, lost, tb, left, note):
    ROWS.append((item, what, code, status, lost, "yes" if tb else "no", left or "-", note))


def probe_user_folder(base: Path) -> None:
    for item, out_arg, label in (("1", ".", "render quick.toml --out ."),
                                 ("1", "", 'render quick.toml --out ""')):
        d = base / f"user{len(ROWS)}"
        d.mkdir()
        shutil.copy(SCENES / "quick.toml", d / "quick.toml")
        (d / "notes.txt").write_text("notes")
        before = tree(d)
        code, _, err, _ = cli(["render", "quick.toml", "--out", out_arg], d)
        row(item, label, code, "-", len(set(before) - set(tree(d))), "Traceback" in err,
            ", ".join(hidden(d)), first_line(err))
    d = base / "dir"
    d.mkdir()
    shutil.copy(SCENES / "quick.toml", d / "quick.toml")
    (d / "other.txt").write_text("x")
    before = tree(d)
    code, _, err, _ = cli(["render", "dir/quick.toml", "--out", "dir"], base)
    row("1", "render dir/quick.toml --out dir", code, "-", len(set(before) - set(tree(d))),
        "Traceback" in err, ", ".join(hidden(d)), first_line(err))


def slow_scene(base: Path) -> Path:
    p = base / "slow.toml"
    p.write_text((SCENES / "quick.toml").read_text().replace("gain = 3.0", "gain = 0.05"))
    return p


def wait_loop(base: Path, name: str, proc, timeout=120) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and proc.poll() is None:
        v = list(base.glob(f".{name}.tmp-*/video.mp4"))
        if v and v[0].stat().st_size > 0:
            time.sleep(1.0)
            return
        time.sleep(0.1)


def probe_concurrent(base: Path) -> None:
    scene = slow_scene(base)
    out = base / "shared"
    p1 = subprocess.Popen([*CLI, "run", str(scene), "--no-plan", "--out", str(out), "--quiet"],
                          cwd=base, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True)
    wait_loop(base, "shared", p1)
    code, _, err, _ = cli(["run", str(scene), "--no-plan", "--out", str(out), "--quiet"], base)
    p1.send_signal(signal.SIGINT)
    p1.communicate(timeout=120)
    row("2", "a second run into the same --out", code, status_of(out), 0, "Traceback" in err,
        "", first_line(err))


def probe_replace(base: Path) -> None:
    out = base / "scene"
    cli(["run", str(SCENES / "quick.toml"), "--out", str(out), "--quiet"], base)
    code, _, err, _ = cli(["run", str(SCENES / "infeasible.toml"), "--out", str(out),
                           "--quiet"], base)
    stale = [n for n in ("trajectory.npz", "video.mp4") if (out / n).exists()]
    row("3", "run infeasible into a folder holding a converged run", code, status_of(out), 0,
        "Traceback" in err, "", "earlier run's files left: " + (", ".join(stale) or "none"))


def probe_signal(base: Path, sig) -> None:
    scene = slow_scene(base)
    name = f"sig{int(sig)}"
    out = base / name
    p = subprocess.Popen([*CLI, "run", str(scene), "--no-plan", "--out", str(out), "--quiet"],
                         cwd=base, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    wait_loop(base, name, p)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    note = ""
    if (out / "trajectory.npz").exists():
        with np.load(out / "trajectory.npz") as z:
            note = (f"{len(z['t'])} frames recorded, last command "
                    f"{'zero' if not np.any(z['qdot_cmd'][-1]) else 'NOT zero'}")
        import imageio.v3 as iio

        note += f", video {sum(1 for _ in iio.imiter(out / 'video.mp4', plugin='FFMPEG'))} frames"
    row("4" if sig == signal.SIGINT else "5", f"{signal.Signals(sig).name} during run",
        p.returncode, status_of(out), 0, "Traceback" in err,
        ", ".join(h for h in hidden(base) if h.startswith(f".{name}")), note)


def probe_unwritable(base: Path) -> None:
    f = base / "afile"
    f.write_text("x")
    code, _, err, _ = cli(["render", str(SCENES / "quick.toml"), "--out", str(f)], base)
    row("5", "render --out an existing file", code, "-", 0 if f.read_text() == "x" else 1,
        "Traceback" in err, ", ".join(h for h in hidden(base) if "afile" in h),
        first_line(err))
    code, _, err, _ = cli(["render", str(SCENES / "quick.toml"), "--out", str(f / "sub")], base)
    row("5", "render --out inside a file", code, "-", 0, "Traceback" in err,
        ", ".join(h for h in hidden(base) if "afile" in h or "sub" in h), first_line(err))


def scene_with(base: Path, name: str, old: str, new: str, src="quick.toml") -> Path:
    text = (SCENES / src).read_text()
    assert old in text, old
    p = base / f"{name}.toml"
    p.write_text(text.replace(old, new, 1))
    return p


def probe_inputs(base: Path) -> None:
    cases = [
        ("6", "run quick.toml --seed -1", [str(SCENES / "quick.toml"), "--seed", "-1"]),
        ("7", "intrinsics_estimate fx = 1e-300", [str(scene_with(
            base, "f", "intrinsics_estimate = [[165,", "intrinsics_estimate = [[1e-300,"))]),
        ("8", "segment_length = 1e-9", [str(scene_with(
            base, "s", "segment_length = 0.02", "segment_length = 1e-9"))]),
        ("14", "segment_threshold_px = 0", [str(scene_with(
            base, "st", "threshold_px = 1.0", "threshold_px = 1.0\nsegment_threshold_px = 0"))]),
        ("14", "converge_frames = 0", [str(scene_with(
            base, "cf", "threshold_px = 1.0", "threshold_px = 1.0\nconverge_frames = 0"))]),
        ("14", "camera_rate_hz = 1e6", [str(scene_with(
            base, "cr", "threshold_px = 1.0", "threshold_px = 1.0\ncamera_rate_hz = 1e6"))]),
        ("14", "principal point outside the image", [str(scene_with(
            base, "pp", "[[164, 0, 163.6], [0, 155.2, 118.8]", "[[164, 0, 5000], [0, 155.2, -3000]"
        ))]),
        ("15", "time_limit = -5", [str(scene_with(base, "tl", "time_limit = 20.0",
                                                  "time_limit = -5"))]),
        ("15", "radius = 1e300", [str(scene_with(base, "r", "radius = 0.0429",
                                                 "radius = 1e300"))]),
        ("15", "camera inside a sphere", [str(scene_with(base, "in", "radius = 0.0429",
                                                         "radius = 9.0"))]),
        ("15", "800 x 600 K at 320 x 240", [str(scene_with(
            base, "res", "resolution = [800, 600]", "resolution = [320, 240]",
            "two_circles.toml"))]),
        ("15", "non-unit normal", [str(scene_with(
            base, "n", "normal = [0.655935, -0.753046, -0.0516835]", "normal = [1.2, -1.4, 0]",
            "two_circles.toml"))]),
    ]
    bom = base / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + (SCENES / "quick.toml").read_bytes())
    cases.append(("15", "UTF-8 BOM (must load)", [str(bom), "--no-video"]))
    fifo = base / "fifo.toml"
    os.mkfifo(fifo)
    cases.append(("14", "a FIFO as the scene file", [str(fifo)]))
    for item, label, args in cases:
        out = base / f"in{len(ROWS)}"
        code, _, err, dt = cli(["run", *args, "--out", str(out), "--quiet"], base, timeout=120)
        row(item, label, code, status_of(out), 0, "Traceback" in err, "",
            f"{dt:.1f} s: " + first_line(err))
    out = base / "noise"
    code, _, err, _ = cli(["estimate", str(SCENES / "quick.toml"), "--noise", "-5", "--out",
                           str(out)], base)
    row("14", "estimate --noise -5", code, "-", 0, "Traceback" in err, "", first_line(err))


def accel_ratio(z) -> float:
    from vs_mujoco.scene.robots import PANDA

    v, t = z["qdot_cmd"], z["t"]
    dv = np.diff(np.vstack([np.zeros(7), v]), axis=0)
    dt = np.diff(t)
    dt = np.concatenate([[dt[0]], dt])
    return float(np.max(np.abs(dv) / dt[:, None] / np.array(PANDA.acceleration_limits)))


def probe_limits(base: Path) -> list[tuple]:
    runs = [("quick", ["scenes/quick.toml"]), ("quick --no-plan", ["scenes/quick.toml",
                                                                   "--no-plan"]),
            ("three_spheres --no-plan", ["scenes/three_spheres.toml", "--no-plan"]),
            ("three_spheres", ["scenes/three_spheres.toml"]),
            ("two_circles --no-plan", ["scenes/two_circles.toml", "--no-plan"]),
            ("two_circles", ["scenes/two_circles.toml"]),
            ("quick, time_limit 0.5", [str(scene_with(base, "tl5", "time_limit = 20.0",
                                                      "time_limit = 0.5"))])]
    out_rows = []
    for label, args in runs:
        out = base / f"lim{len(out_rows)}"
        cli(["run", *[str(ROOT / a) if a.startswith("scenes/") else a for a in args],
             "--out", str(out), "--quiet", "--no-video"], base)
        r = json.loads((out / "result.json").read_text())
        with np.load(out / "trajectory.npz") as z:
            out_rows.append((label, r["status"], r["end_frame"], r["frames"],
                             r["braking_frames"], accel_ratio(z),
                             "zero" if not np.any(z["qdot_cmd"][-1]) else "NOT zero",
                             r["final_error_px"], r["final_error_frame"]))
    return out_rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", default=None, help="work in this folder and keep it")
    a = ap.parse_args()
    base = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="vs_probe_"))
    base.mkdir(parents=True, exist_ok=True)
    try:
        probe_user_folder(base)
        probe_concurrent(base)
        probe_replace(base)
        probe_signal(base, signal.SIGINT)
        probe_signal(base, signal.SIGTERM)
        probe_unwritable(base)
        probe_inputs(base)
        lim = probe_limits(base)
    finally:
        if not a.keep:
            shutil.rmtree(base, ignore_errors=True)
    print("| item | what | exit | status | user files lost | traceback | hidden left | note |")
    print("|---|---|---|---|---|---|---|---|")
    for r in ROWS:
        print("| " + " | ".join(str(x).replace("|", "/") for x in r) + " |")
    print("\n| run | status | end frame | frames | braking frames | max accel / limit | "
          "last command | final error px | at frame |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in lim:
        print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} | {r[4]} | {r[5]:.3f} | {r[6]} | "
              f"{r[7]:.2f} | {r[8]} |" if r[7] is not None else
              f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} | {r[4]} | {r[5]:.3f} | {r[6]} | - | - |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
