"""The scene's primitives (geometry/primitives.py): frozen records, each target tagged with
its kind (the layer above dispatches on it), and what the loader builds from a scene file."""

import dataclasses

import numpy as np
import pytest
from conftest import SCENES

from vs_mujoco.geometry.primitives import Circle, Obstacle, Sphere, Target


def test_records_are_frozen_and_tagged():
    c = Circle("c", np.zeros(3), np.array([0, 0, 1.0]), 0.05, (1.0, 0.0, 0.0))
    s = Sphere("s", np.ones(3), 0.02, (0.0, 1.0, 0.0))
    o = Obstacle(np.zeros(3), 0.1, 0.01)
    assert (c.kind, s.kind, c.width) == ("circle", "sphere", 0.0)
    assert isinstance(c, Target) and isinstance(s, Target) and not isinstance(o, Target)
    for rec, name in ((c, "radius"), (s, "center"), (o, "safe_distance")):
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(rec, name, 1.0)
    assert dataclasses.replace(c, width=0.05).width == c.radius  # a full disc


def test_the_loader_builds_them_from_the_scene_file():
    """two_circles.toml's and three_spheres.toml's targets, as their TOML writes them (read
    here with tomllib): name, centre, unit normal, radius, ring width and colour."""
    import tomllib

    from vs_mujoco.scene.loader import load_scene

    for f, cls in (("two_circles.toml", Circle), ("three_spheres.toml", Sphere)):
        raw = tomllib.loads((SCENES / f).read_text())["targets"]
        got = load_scene(SCENES / f).targets
        assert len(got) == len(raw)
        for t, r in zip(got, raw, strict=True):
            assert type(t) is cls and t.name == r["name"] and t.radius == r["radius"]
            np.testing.assert_allclose(t.center, r["center"])
            if cls is Circle:
                n = np.asarray(r["normal"], float)
                np.testing.assert_allclose(t.normal, n / np.linalg.norm(n), atol=1e-15)
                assert np.linalg.norm(t.normal) == pytest.approx(1.0, abs=1e-15)
