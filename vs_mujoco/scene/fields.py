"""Reading TOML fields with errors that name the file and the field, state the range
expected, quote the value as the user wrote it and give a fix that can be pasted
(:class:`FieldReader`, :func:`config_table`, :func:`toml_value`).
"""

from __future__ import annotations

import math
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from vs_mujoco.exceptions import SceneError
from vs_mujoco.geometry.camera import Intrinsics

__all__ = ["FieldReader", "config_table", "toml_value"]


def toml_value(v: Any, digits: int = 12) -> str:
    """A value as it is written in TOML (numbers plain, lists in brackets, strings quoted):
    messages quote what the user wrote, and fixes can be pasted."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        f = float(v)
        if math.isnan(f):
            return "nan"
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        return f"{f:.{digits}g}"
    if isinstance(v, list | tuple | np.ndarray):
        return "[" + ", ".join(toml_value(x, digits) for x in v) + "]"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(x, digits)}" for k, x in v.items()) + " }"
    return repr(v)


def _range_text(lo: float | None, hi: float | None, lo_open: bool, unit: str) -> str:
    """The range [lo, hi] (or (lo, hi], >= lo, <= hi) as a message states it."""
    u = f" {unit}" if unit else ""
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}]{u}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo:g}{u}"
    return f"<= {hi:g}{u}"


# ----------------------------------------------------------------------------------------------
# Field parsers: each raises SceneError with the file and the dotted field name.


class FieldReader:
    """Reads the fields of one scene file; every error is a :class:`SceneError` naming the
    file and the dotted field (``controller.gain``, ``targets[1].radius``)."""

    def __init__(self, path: Path):
        self.path = path

    def err(self, fld: str, msg: str) -> SceneError:
        return SceneError(str(self.path), fld, msg)

    def table(self, data: dict, key: str, allowed: set[str], required: bool) -> dict:
        if key not in data:
            if required:
                raise self.err(key, f"missing table [{key}]; add it (see "
                               "docs/guide/scene-format.md)")
            return {}
        t = data[key]
        if not isinstance(t, dict):
            raise self.err(key, f"must be a table, got {type(t).__name__}")
        self.no_unknown(t, allowed, key)
        return t

    def no_unknown(self, t: dict, allowed: set[str], where: str) -> None:
        unknown = sorted(set(t) - allowed)
        if unknown:
            raise self.err(f"{where}.{unknown[0]}" if where else unknown[0],
                           f"unknown key; allowed keys here: {', '.join(sorted(allowed))}")

    def number(self, t: dict, key: str, where: str, *, default: Any = None,
               lo: float | None = None, hi: float | None = None, lo_open: bool = False,
               integer: bool = False, unit: str = "") -> Any:
        """A number in [lo, hi] (``lo_open``: (lo, hi]); the message states the range, the
        value as written and, when there is a default, a line that can be pasted."""
        fld = f"{where}.{key}" if where else key
        if key not in t:
            if default is None:
                raise self.err(fld, "missing; it is required "
                               f"({_range_text(lo, hi, lo_open, unit)})")
            return default
        v = t[key]
        rng = _range_text(lo, hi, lo_open, unit) if (lo is not None or hi is not None) else ""
        fix = f"; e.g. {key} = {toml_value(default)}" if default is not None else ""
        what = "an integer" if integer else "a number"
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.err(fld, f"must be {what}{' ' + rng if rng else ''}, got "
                           f"{toml_value(v)}{fix}")
        if integer and not isinstance(v, int):
            raise self.err(fld, f"must be an integer{' ' + rng if rng else ''}, got "
                           f"{toml_value(v)}{fix}")
        if not math.isfinite(v):
            raise self.err(fld, f"must be a finite number{' ' + rng if rng else ''}, got "
                           f"{toml_value(v)}{fix}")
        if (lo is not None and (v < lo or (lo_open and v == lo))) or (hi is not None and v > hi):
            raise self.err(fld, f"must be {rng}, got {toml_value(v)}{fix}")
        return int(v) if integer else float(v)

    def vector(self, t: dict, key: str, where: str, n: int, *, default: Any = None) -> np.ndarray:
        fld = f"{where}.{key}" if where else key
        if key not in t:
            if default is None:
                raise self.err(fld, f"missing; give a list of {n} numbers")
            return np.array(default, dtype=float)
        v = t[key]
        if not isinstance(v, list) or len(v) != n:
            got = f"a list of length {len(v)}" if isinstance(v, list) else toml_value(v)
            raise self.err(fld, f"must be a list of {n} numbers, got {got}")
        if any(isinstance(x, bool) or not isinstance(x, int | float) for x in v):
            raise self.err(fld, f"must contain only numbers, got {toml_value(v)}")
        arr = np.array(v, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise self.err(fld, f"must contain only finite numbers, got {toml_value(v)}")
        return arr

    def boolean(self, t: dict, key: str, where: str, default: bool) -> bool:
        if key not in t:
            return default
        if not isinstance(t[key], bool):
            raise self.err(f"{where}.{key}", f"must be true or false, got {toml_value(t[key])}")
        return t[key]

    def choice(self, t: dict, key: str, where: str, options: tuple[str, ...], default: str) -> str:
        v = t.get(key, default)
        if v not in options:
            raise self.err(f"{where}.{key}", f"must be one of {', '.join(map(toml_value, options))}"
                           f"; got {toml_value(v)}")
        return v

    def intrinsics(self, t: dict, key: str, where: str, res: tuple[int, int],
                   default: Any = None) -> Intrinsics:
        fld = f"{where}.{key}"
        if key not in t:
            if default is None:
                raise self.err(fld, "missing; give the 3x3 matrix [[fx,0,cx],[0,fy,cy],[0,0,1]]")
            return default
        K = t[key]
        ok = isinstance(K, list) and len(K) == 3 and all(
            isinstance(r, list) and len(r) == 3 and all(
                isinstance(x, int | float) and not isinstance(x, bool) for x in r) for r in K)
        if not ok:
            raise self.err(fld, f"must be a 3x3 list of numbers, got {toml_value(K)}")
        Km = np.array(K, dtype=float)
        if not np.all(np.isfinite(Km)):
            raise self.err(fld, f"must contain only finite numbers, got {toml_value(K)}")
        if Km[0, 1] != 0 or Km[1, 0] != 0 or Km[2, 0] != 0 or Km[2, 1] != 0 or Km[2, 2] != 1:
            raise self.err(fld, "must have the form [[fx,0,cx],[0,fy,cy],[0,0,1]] (no skew), got "
                           f"{toml_value(K)}")
        w, h = res
        size = max(w, h)
        # fx >= 0.05 max(W, H): a field of view under ~170 deg; fx <= 100 max(W, H): over ~0.6
        flo, fhi = 0.05 * size, 100.0 * size
        for name, f in (("fx", Km[0, 0]), ("fy", Km[1, 1])):
            if not flo <= f <= fhi:
                raise self.err(fld, f"focal length {name} = {toml_value(f)} px is outside "
                               f"[{toml_value(flo)}, {toml_value(fhi)}] px for a {w} x {h} image "
                               "(a field of view between about 0.6 and 170 deg); e.g. "
                               f"{name} = {toml_value(round(0.9 * size, 1))}")
        cx, cy = Km[0, 2], Km[1, 2]
        if not (-0.5 <= cx <= w - 0.5 and -0.5 <= cy <= h - 0.5):
            raise self.err(fld, f"principal point (cx, cy) = ({toml_value(cx)}, {toml_value(cy)}) "
                           f"px is outside the {w} x {h} image (cx in [-0.5, {w - 0.5}], cy in "
                           f"[-0.5, {h - 0.5}]); the image centre is ({(w - 1) / 2}, "
                           f"{(h - 1) / 2}). If K was calibrated at another resolution, scale "
                           "fx, cx by the width ratio and fy, cy by the height ratio")
        return Intrinsics.from_matrix(Km, *res)


def config_table(ctx: FieldReader, data: dict, key: str, cls: type, choices: dict) -> Any:
    """Parse a flat table of scalars into a config dataclass: its defaults, and each number
    within the range declared on its field (:func:`vs_mujoco.scene.settings.bounded`)."""
    defaults = cls()
    names = {f.name: f for f in fields(cls)}
    t = ctx.table(data, key, set(names), required=False)
    kwargs: dict[str, Any] = {}
    for name, f in names.items():
        d = getattr(defaults, name)
        m = f.metadata
        if name in choices:
            kwargs[name] = ctx.choice(t, name, key, choices[name], d)
        elif isinstance(d, bool):
            kwargs[name] = ctx.boolean(t, name, key, d)
        else:
            kwargs[name] = ctx.number(t, name, key, default=d, integer=isinstance(d, int),
                                      lo=m.get("lo"), hi=m.get("hi"),
                                      lo_open=m.get("lo_open", False), unit=m.get("unit", ""))
    return cls(**kwargs)
