"""Reading scene fields (scene/fields.py): values quoted as TOML writes them (checked by
reading them back with tomllib), ranges enforced at their ends, and messages that name the
file and the dotted field and give a fix that parses to the default."""

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from vs_mujoco.exceptions import SceneError
from vs_mujoco.scene.fields import FieldReader, config_table, toml_value
from vs_mujoco.scene.settings import bounded

F = FieldReader(Path("s.toml"))


@pytest.mark.parametrize("v", [True, False, 0, -17, 2**40, 0.1, -1.5e-300, 1e300, 2.0 / 3.0,
                               "plain", 'say "hi"', "back\\slash", [1, 2.5, "x"],
                               [[1, 2], [3, 4]], {"a": 1, "b": [0.5, True]}])
def test_toml_value_reads_back_equal(v):
    """tomllib reads ``x = toml_value(v)`` back as v (floats to 12 significant digits)."""
    back = tomllib.loads(f"x = {toml_value(v)}")["x"]
    if isinstance(v, float):
        assert back == pytest.approx(v, rel=1e-11)
    else:
        assert back == v and type(back) is type(v)


def test_toml_value_of_numpy_and_non_finite_numbers():
    assert toml_value(np.int64(3)) == "3" and toml_value(np.float32(0.5)) == "0.5"
    assert toml_value(np.array([1.0, 2.0])) == "[1, 2]"
    assert [toml_value(x) for x in (math.inf, -math.inf, math.nan)] == ["inf", "-inf", "nan"]
    assert math.isinf(tomllib.loads(f"x = {toml_value(-math.inf)}")["x"])
    assert toml_value(1 / 3, digits=3) == "0.333"


def _err(fn, *a, **kw):
    with pytest.raises(SceneError) as e:
        fn(*a, **kw)
    assert e.value.path == "s.toml"
    return e.value


def test_number_range_at_its_ends():
    """[lo, hi] admits both ends; (lo, hi] refuses lo; just outside either end is refused
    with the range, the value as written and a fix whose line tomllib reads as the default."""
    rd = dict(lo=0.0, hi=2.0, default=0.5, unit="m")
    assert F.number({"k": 0.0}, "k", "t", **rd) == 0.0
    assert F.number({"k": 2}, "k", "t", **rd) == 2.0
    assert F.number({}, "k", "t", **rd) == 0.5
    e = _err(F.number, {"k": 2.0000001}, "k", "t", **rd)
    assert e.field == "t.k" and e.detail.startswith("must be in [0, 2] m, got 2.0000001")
    fix = re.search(r"e\.g\. (.*)$", e.detail).group(1)
    assert tomllib.loads(fix) == {"k": 0.5}
    e = _err(F.number, {"k": 0.0}, "k", "t", lo=0.0, hi=2.0, lo_open=True, default=0.5)
    assert "must be in (0, 2], got 0" in e.detail
    assert F.number({"k": 1e-300}, "k", "t", lo=0.0, lo_open=True, default=1.0) == 1e-300
    assert "must be > 0" in _err(F.number, {"k": -1}, "k", "t", lo=0.0, lo_open=True,
                                 default=1.0).detail
    assert "must be <= 3" in _err(F.number, {"k": 4}, "k", "", hi=3.0, default=1).detail


def test_number_types():
    """Booleans, strings, non-integers where an integer is asked, and inf/nan are refused;
    a missing field without default names the range it wants."""
    assert "must be a number" in _err(F.number, {"k": True}, "k", "t", default=1.0).detail
    assert 'got "3"' in _err(F.number, {"k": "3"}, "k", "t", default=1.0).detail
    e = _err(F.number, {"k": 2.5}, "k", "t", integer=True, lo=1, hi=9, default=2)
    assert e.detail == "must be an integer in [1, 9], got 2.5; e.g. k = 2"
    assert F.number({"k": 3}, "k", "t", integer=True, default=2) == 3
    assert "finite" in _err(F.number, {"k": math.inf}, "k", "t", default=1.0).detail
    assert "finite" in _err(F.number, {"k": math.nan}, "k", "t", lo=0.0, default=1.0).detail
    e = _err(F.number, {}, "k", "t", lo=1.0, unit="px")
    assert e.detail == "missing; it is required (>= 1 px)" and e.field == "t.k"


def test_vectors_booleans_choices_and_tables():
    np.testing.assert_array_equal(F.vector({"v": [1, 2, 3]}, "v", "t", 3), [1.0, 2.0, 3.0])
    assert "a list of length 2" in _err(F.vector, {"v": [1, 2]}, "v", "t", 3).detail
    assert "only numbers" in _err(F.vector, {"v": [1, True, 2]}, "v", "t", 3).detail
    assert "finite" in _err(F.vector, {"v": [1, math.nan, 2]}, "v", "t", 3).detail
    np.testing.assert_array_equal(F.vector({}, "v", "t", 2, default=(4, 5)), [4.0, 5.0])
    assert F.boolean({}, "b", "t", True) is True
    assert "true or false" in _err(F.boolean, {"b": 1}, "b", "t", False).detail
    assert F.choice({}, "c", "t", ("x", "y"), "y") == "y"
    e = _err(F.choice, {"c": "z"}, "c", "t", ("x", "y"), "x")
    assert e.detail == 'must be one of "x", "y"; got "z"' and e.field == "t.c"
    assert _err(F.table, {}, "camera", {"a"}, True).field == "camera"
    assert F.table({}, "camera", {"a"}, False) == {}
    e = _err(F.table, {"camera": {"a": 1, "zz": 2, "b": 3}}, "camera", {"a"}, True)
    assert e.field == "camera.b" and e.detail == "unknown key; allowed keys here: a"


def test_intrinsics_bounds():
    """The focal length within [0.05, 100] x max(W, H), the principal point within the
    pixel area [-0.5, W - 0.5] x [-0.5, H - 0.5], no skew, and K's last row (0, 0, 1)."""
    res = (320, 240)

    def K(fx=300.0, cx=159.5, cy=119.5, skew=0.0, last=1.0):
        return {"K": [[fx, skew, cx], [0, fx, cy], [0, 0, last]]}

    k = F.intrinsics(K(), "K", "camera", res)
    assert (k.fx, k.cx, k.cy, k.width, k.height) == (300.0, 159.5, 119.5, 320, 240)
    assert F.intrinsics(K(fx=16.0, cx=-0.5, cy=239.5), "K", "camera", res).fx == 16.0
    assert F.intrinsics(K(fx=32000.0), "K", "camera", res).fx == 32000.0
    assert "outside [16, 32000] px" in _err(F.intrinsics, K(fx=15.9), "K", "camera",
                                            res).detail
    _err(F.intrinsics, K(fx=32000.1), "K", "camera", res)
    assert "principal point" in _err(F.intrinsics, K(cx=319.6), "K", "camera", res).detail
    _err(F.intrinsics, K(cy=-0.6), "K", "camera", res)
    assert "no skew" in _err(F.intrinsics, K(skew=1.0), "K", "camera", res).detail
    assert "no skew" in _err(F.intrinsics, K(last=2.0), "K", "camera", res).detail
    assert "3x3" in _err(F.intrinsics, {"K": [[1, 2], [3, 4]]}, "K", "camera", res).detail
    assert _err(F.intrinsics, {}, "K", "camera", res).field == "camera.K"


@dataclass(frozen=True)
class _Cfg:
    gain: float = bounded(2.0, 0.0, 10.0, lo_open=True, unit="1/s")
    steps: int = bounded(5, 1, 100)
    on: bool = True
    mode: str = "a"


def test_config_table_reads_a_flat_table_into_its_dataclass():
    """Defaults where a key is absent; each number checked against the range on its field
    (the field's unit in the message); integers stay integers; choices from the table."""
    got = config_table(F, {"c": {"gain": 3, "on": False}}, "c", _Cfg, {"mode": ("a", "b")})
    assert got == _Cfg(gain=3.0, steps=5, on=False, mode="a")
    assert type(got.steps) is int and type(got.gain) is float
    assert config_table(F, {}, "c", _Cfg, {"mode": ("a", "b")}) == _Cfg()
    e = _err(config_table, F, {"c": {"gain": 0}}, "c", _Cfg, {"mode": ("a", "b")})
    assert e.field == "c.gain" and e.detail.startswith("must be in (0, 10] 1/s, got 0")
    assert _err(config_table, F, {"c": {"steps": 1.5}}, "c", _Cfg, {}).field == "c.steps"
    assert _err(config_table, F, {"c": {"mode": "q"}}, "c", _Cfg,
                {"mode": ("a", "b")}).field == "c.mode"
    assert _err(config_table, F, {"c": {"gian": 1}}, "c", _Cfg, {}).field == "c.gian"
