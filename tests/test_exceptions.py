"""The error types (vs_mujoco/exceptions.py): one root, the messages' form, the attributes
the CLI and the sweep's workers read, and a copy through pickle (a worker's error crosses to
its parent that way) equal to the original."""

import pickle

import pytest

import vs_mujoco.exceptions as ex


def test_every_error_is_a_vs_mujoco_error():
    """Every exported class derives from VsMujocoError (the CLI's last handler, exit 1),
    and InvalidArgumentError is also a ValueError (callers that catch ValueError keep
    working)."""
    assert set(ex.__all__) == {n for n in dir(ex) if n.endswith("Error")}
    for name in ex.__all__:
        assert issubclass(getattr(ex, name), ex.VsMujocoError), name
    assert issubclass(ex.InvalidArgumentError, ValueError)
    assert not issubclass(ex.SceneError, ValueError)


def test_scene_error_names_file_and_field_and_survives_pickle():
    e = ex.SceneError("scenes/a.toml", "targets[1].radius", "must be > 0 m, got 0")
    assert str(e) == "scenes/a.toml: [targets[1].radius] must be > 0 m, got 0"
    assert (e.path, e.field, e.detail) == ("scenes/a.toml", "targets[1].radius",
                                           "must be > 0 m, got 0")
    c = pickle.loads(pickle.dumps(e))
    assert type(c) is ex.SceneError and str(c) == str(e)
    assert (c.path, c.field, c.detail) == (e.path, e.field, e.detail)


def test_unreachable_pose_residuals_in_mm_and_rad():
    """The residuals are stored in SI and printed in mm (3 decimals) and rad (2 digits)."""
    e = ex.UnreachablePoseError("no IK solution", 0.0123456, 0.000789)
    assert str(e) == "no IK solution (residual 12.346 mm, 7.89e-04 rad)"
    assert e.position_residual_m == 0.0123456 and e.rotation_residual_rad == 0.000789
    c = pickle.loads(pickle.dumps(e))
    assert str(c) == str(e) and c.detail == "no IK solution"
    assert (c.position_residual_m, c.rotation_residual_rad) == (0.0123456, 0.000789)


def test_storage_error_keeps_its_path():
    e = ex.StorageError("disk full writing out/a.json (0 B free)", "out/a.json")
    c = pickle.loads(pickle.dumps(e))
    assert (str(c), c.path) == ("disk full writing out/a.json (0 B free)", "out/a.json")
    assert ex.StorageError("x").path == ""


@pytest.mark.parametrize("name", ["ControlError", "DependencyError", "EstimationError",
                                  "OutputError", "PlanInfeasibleError", "ProjectionError",
                                  "TargetNotVisibleError", "InvalidArgumentError"])
def test_plain_errors_carry_their_message(name):
    cls = getattr(ex, name)
    c = pickle.loads(pickle.dumps(cls("what went wrong")))
    assert type(c) is cls and str(c) == "what went wrong"
