"""Cross-check of the circle interaction matrices against machinevision-toolbox-python's
``CentralCamera.visjac_e``: per-row relative errors, against central finite differences
under exactly integrated camera twists, of the toolbox as shipped, the toolbox corrected and
the project's ``interaction_matrix``, on N random circles.

Each row's error is its largest difference from the finite differences over the reference
row's largest entry; printed are the largest and the median over the circles, and the
largest difference between the corrected toolbox and the project's matrices. The toolbox's
matrix is mapped to the project's features by the chain rule through the conic-to-features
conversion. The corrections, the conversion and the comparison are those of
``tests/geometry/test_crosscheck_mvtb.py`` (imported from it, so that what is printed is what
the test asserts on). Also printed: the toolbox's own rows (E0..E4) with each correction left
out in turn.

Needs the optional toolbox: ``sh scripts/install_crosscheck.sh``.

Example:
    python scripts/crosscheck_mvtb.py --n 20 --seed 0
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

import numpy as np

TESTS = Path(__file__).resolve().parent.parent / "tests"
CONIC_ROWS = ("E0", "E1", "E2", "E3", "E4")


def print_table(title: str, rows: tuple[str, ...], columns: dict[str, np.ndarray]) -> None:
    """One line per row: for each column of (n, F) errors, the largest and the median."""
    print(f"\n{title}: relative error per row, largest (median) over the circles")
    print(f"  {'row':<6}" + "".join(f"{name:>26}" for name in columns))
    for j, row in enumerate(rows):
        cells = "".join(f"{f'{a[:, j].max():.1e} ({np.median(a[:, j]):.1e})':>26}"
                        for a in columns.values())
        print(f"  {row:<6}{cells}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=20, help="number of random circles (20)")
    p.add_argument("--seed", type=int, default=0, help="seed of the circles (0)")
    args = p.parse_args()
    if importlib.util.find_spec("machinevisiontoolbox") is None:
        sys.exit("machinevision-toolbox-python is not installed: run "
                 "`sh scripts/install_crosscheck.sh` (the crosscheck extra)")
    sys.path[:0] = [str(TESTS), str(TESTS / "geometry")]
    import machinevisiontoolbox
    import test_crosscheck_mvtb as xc

    from vs_mujoco.geometry.features import KIND_NAMES

    print(f"machinevision-toolbox-python {machinevisiontoolbox.__version__}, "
          f"{args.n} circles, seed {args.seed}")
    errors = xc.crosscheck(args.n, args.seed)
    for kind in xc.KINDS:
        print_table(f"feature kind {kind!r}", KIND_NAMES[kind], errors[kind])
        print(f"  corrected toolbox vs interaction_matrix, largest row difference: "
              f"{xc.agreement(kind, args.n, args.seed).max():.1e}")
    print_table("the toolbox's own rows (conic coefficients)", CONIC_ROWS, errors["conic"])
    left_out = {f"without {c}": xc.conic_errors(tuple(k for k in xc.CORRECTIONS if k != c),
                                                args.n, args.seed) for c in xc.CORRECTIONS}
    print_table("the toolbox's rows with one correction left out", CONIC_ROWS, left_out)


if __name__ == "__main__":
    main()
