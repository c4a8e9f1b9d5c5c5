"""``python -m vs_mujoco.cli``: the same as the ``vs-mujoco`` command."""

import sys

from vs_mujoco.cli.main import main

sys.exit(main())
