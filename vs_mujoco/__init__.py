"""vs_mujoco: visual servoing path-planning with elliptical projections on a simulated Panda.

The data flow, one module per stage::

    scene file -> scene.load_scene -> model.build_model / robot.Kinematics
      -> simulation.Simulation.render_camera -> extraction.extract_ellipses
      -> features (+ noise) -> estimation.estimate_displacement -> planner -> control
      -> simulation.Simulation.step -> next image
"""

import os as _os

# Offscreen rendering: EGL unless the user chose a backend (must be set before mujoco loads GL).
_os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"

__all__ = ["__version__"]
