"""How long the scene families take to generate (the aim: 100 scenes of a family in at most
2 minutes on two cores). Prints one line per family and kind; writes nothing but the scenes,
into a temporary folder that is removed afterwards.

    python scripts/family_generation.py [--n 100] [--seed 8100] [--jobs 2]
                                        [--families fov,occlusion,rotation,easy]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path


def _one(args) -> float:
    family, kind, seed, out = args
    from vs_mujoco.exceptions import SceneError
    from vs_mujoco.studies.families import family_scene

    t0 = time.perf_counter()
    try:
        family_scene(family, kind, seed, Path(out))
    except SceneError:
        return -(time.perf_counter() - t0)  # no valid scene for this seed: counted, negative
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--seed", type=int, default=8100)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--families", default="fov,occlusion,rotation,easy")
    a = ap.parse_args()
    from vs_mujoco.studies.families import KINDS

    with tempfile.TemporaryDirectory() as tmp, \
            ProcessPoolExecutor(a.jobs, mp_context=get_context("spawn")) as ex:
        for family in a.families.split(","):
            for kind in KINDS[family]:
                t0 = time.perf_counter()
                times = list(ex.map(_one, [(family, kind, s, f"{tmp}/{family}_{kind}")
                                           for s in range(a.seed, a.seed + a.n)]))
                wall = time.perf_counter() - t0
                failed = sum(x < 0 for x in times)
                per = sorted(abs(x) for x in times)
                print(f"{family} {kind}: {a.n} seeds in {wall:.0f} s with {a.jobs} jobs "
                      f"({60 * a.n / wall:.0f} scenes/min; {failed} without a valid scene); "
                      f"per scene median {per[len(per) // 2]:.2f} s, max {per[-1]:.2f} s",
                      flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
