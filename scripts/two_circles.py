"""The paper's scenario two_circles (Sect. 5), planned and baseline, with the paper's numbers.

    python scripts/two_circles.py [--out out/paper] [--docs]

Same as `python scripts/reproduce_paper.py two_circles`.
"""

import runpy
import sys
from pathlib import Path

sys.argv = [sys.argv[0], "two_circles", *sys.argv[1:]]
runpy.run_path(str(Path(__file__).with_name("reproduce_paper.py")), run_name="__main__")
