"""The paper's scenario three_spheres (Sect. 5), planned and baseline, with the paper's numbers.

    python scripts/three_spheres.py [--out out/paper] [--docs]

Same as `python scripts/reproduce_paper.py three_spheres`.
"""

import runpy
import sys
from pathlib import Path

sys.argv = [sys.argv[0], "three_spheres", *sys.argv[1:]]
runpy.run_path(str(Path(__file__).with_name("reproduce_paper.py")), run_name="__main__")
