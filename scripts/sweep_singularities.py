"""Why the failed runs of sweep folders failed, seen from the arm: per failed run, the smallest
singular value of the camera Jacobian on the way (trajectory.npz's joints, the scene's robot),
and at that frame the elbow's angle (joint 3, whose zero is the stretched arm of the UR5), the
distance of joint 5's axis from a multiple of pi (the UR5's wrist singularity), the wrist
point's distance from the shoulder against the arm's reach, and the smallest joint-limit margin.

    python scripts/sweep_singularities.py SWEEP_FOLDER [SWEEP_FOLDER ...]

Prints one line per failed run, then per folder and strategy the failed runs whose arm came
within 0.01 of a singular configuration.
"""

from __future__ import annotations

import argparse
import csv
from collections import Counter
from pathlib import Path

import numpy as np

from vs_mujoco.scene.loader import load_scene
from vs_mujoco.sim.robot import Kinematics

#: a smallest singular value below this counts as at a singular configuration
AT_SINGULARITY = 0.01


def failed_run_line(folder: Path, row: dict) -> tuple[str, bool]:
    """The line of one failed run and whether its arm came within AT_SINGULARITY."""
    scene = load_scene(folder / "scenes" / f"{row['name']}.toml")
    kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
    z = np.load(folder / "runs" / row["name"] / row["run"] / "trajectory.npz")
    q = z["q"]
    sv = np.array([kin.jacobian_smin(x) for x in q])
    i = int(np.argmin(sv))
    kin.camera_pose(q[i])
    wrist = float(np.linalg.norm(kin.data.oMf[kin.wrist_frame_id].translation - kin.shoulder()))
    q5 = abs((q[i][4] + np.pi / 2) % np.pi - np.pi / 2)
    line = (f"{folder.name} {row['name']} {row['run']} {row['failure']}: smallest singular "
            f"value {sv.min():.4f} at t = {z['t'][i]:.2f} of {z['t'][-1]:.2f} s; there joint 3 "
            f"{q[i][2]:+.2f} rad, joint 5 {q5:.2f} rad from a multiple of pi, wrist "
            f"{wrist:.3f} of {kin.wrist_reach_m():.3f} m from the shoulder, joint-limit margin "
            f"{kin.limit_margin(q[i]):.2f} rad")
    return line, bool(sv.min() < AT_SINGULARITY)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path)
    a = ap.parse_args()
    singular: Counter[tuple[str, str]] = Counter()
    failed: Counter[tuple[str, str]] = Counter()
    for folder in a.folders:
        with open(folder / "sweep.csv", newline="") as f:
            rows = [r for r in csv.DictReader(f) if r["success"] != "True"]
        for r in rows:
            line, at = failed_run_line(folder, r)
            print(line)
            failed[(folder.name, r["run"])] += 1
            singular[(folder.name, r["run"])] += at
    for key, n in sorted(failed.items()):
        print(f"{key[0]} {key[1]}: {singular[key]} of {n} failed runs within "
              f"{AT_SINGULARITY} of a singular configuration")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
