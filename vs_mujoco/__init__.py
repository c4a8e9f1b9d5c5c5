"""vs_mujoco: visual servoing path-planning with elliptical projections on a simulated arm.

One sub-package per layer; a package imports only from the packages before it in this list
(checked by ``tests/test_layering.py``)::

    exceptions   the error types
    geometry     frames, camera, projection, features, path, distortion
    scene        settings types, colours, the scene-file loader
    perception   sensor models, ellipse extraction, VVS estimation
    sim          kinematics (Pinocchio), MuJoCo model and simulation, the two views
    servo        IBVS control, reference, the servo loop, evaluation, the run record
    planning     the polynomial planner, its constraints, time law, arm-awareness
    pipeline     the stages chained into a run, the strategies
    outputs      the files of a run: JSON, figures, video, recording, reports
    studies      compare, random scenes, families, sweeps, robustness
    envs         the Gymnasium environment (the ``envs`` extra)
    cli          the ``vs-mujoco`` command

The data flow of a run::

    scene file -> scene.loader.load_scene -> sim.views.resolve_views
      -> sim.simulation.Simulation.render_camera (perception.sensor.Sensor.capture)
      -> perception.extraction.detect_targets -> perception.extraction.measured_features
      -> perception.estimation.estimate_displacement -> planning.scene_planner.plan_scene
      -> servo.control.ibvs_twist -> servo.control.JointCommand
      -> sim.simulation.Simulation.step -> next image           (servo.loop.servo_loop)
"""

import os as _os

# Offscreen rendering: EGL unless the user chose a backend (must be set before mujoco loads GL).
# Set but empty counts as unset: MuJoCo would take it for its default, GLFW, which needs a
# display.
if not _os.environ.get("MUJOCO_GL"):
    _os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.3.0"

__all__ = ["__version__"]
