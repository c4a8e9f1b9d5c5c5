"""Image trajectories of the targets along the unplanned path (b = d = 0, eq. 23) between the
true ends of a scene: how far they leave the image, how close the spheres come.

Example:
    python scripts/straight_path.py scenes/two_circles.toml --out docs/two_circles_straight.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from vs_mujoco.studies.straight_path import straight_path_report


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scene")
    p.add_argument("--out", default=None, help="PNG to write (default out/<scene>_straight.png)")
    args = p.parse_args()
    out = Path(args.out or f"out/{Path(args.scene).stem}_straight.png")
    rep = straight_path_report(args.scene, out)
    print(f"min field-of-view margin on the straight path: {rep['min_fov_margin_px']:.1f} px "
          f"(negative: outside the image) at w = {rep['w_min_fov']:.2f}")
    if rep["min_gap_px"] is not None:
        print(f"min gap between sphere images: {rep['min_gap_px']:.1f} px "
              f"(negative: overlap) at w = {rep['w_min_gap']:.2f}")
    print(f"wrote {out}")
    np.set_printoptions(precision=3)


if __name__ == "__main__":
    main()
