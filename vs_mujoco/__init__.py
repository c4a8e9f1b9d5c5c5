"""vs_mujoco: visual servoing path-planning with elliptical projections on a simulated Panda.

The data flow, one module per stage::

    scene file -> scene.load_scene -> views.resolve_views
      -> model.build_model (MuJoCo) / robot.Kinematics (Pinocchio)
      -> simulation.Simulation.render_camera (sensor.Sensor.capture: distortion, blur, noise)
      -> extraction.detect_targets (sensor.extraction_options)
      -> extraction.measured_features (+ features.add_uniform_noise)
      -> estimation.estimate_displacement -> planner.plan_path (path.PolynomialPath)
      -> control.ibvs_twist -> control.JointCommand (robot.Kinematics.camera_jacobian)
      -> simulation.Simulation.step -> next image          (the loop: loop.servo_loop)

Chained by pipeline (estimate_scene, plan_scene) and run.run_scene; compare, sweep and
random_scenes build on them; cli exposes every stage.
"""

import os as _os

# Offscreen rendering: EGL unless the user chose a backend (must be set before mujoco loads GL).
# Set but empty counts as unset: MuJoCo would take it for its default, GLFW, which needs a
# display.
if not _os.environ.get("MUJOCO_GL"):
    _os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"

__all__ = ["__version__"]
