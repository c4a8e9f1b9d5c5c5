"""Moment-based feature vectors and their interaction matrices (eqs. 13-19, Table 1).

Values are in normalised image coordinates (K = I) and twists are the camera's
``[v, omega]`` (m/s, rad/s) expressed in the *current* camera frame; the sign convention is

    d s / dt = L @ [v, omega]        (static scene, moving camera).

Feature kinds (per target):

* ``"circle"``  eq. (13): ``[Xbar, Ybar, Xmax, Ymax, Xmin, Ymin]``
* ``"sphere"``  eq. (18): ``[Xbar, Ybar, 1/m00]``
* ``"moments"`` Table 1 circle: ``[Xbar, Ybar, mu20, mu11, mu02]``
* ``"sphere_moments"`` Table 1 sphere: ``[Xbar, Ybar, (mu20 + mu02)/2]``

Correction to the paper: eq. (15)'s L_Ybar has ``1 + Ybar^2 - mu02`` in its omega_x entry; the
finite differences give ``1 + Ybar^2 + mu02``, used here, and the
L_Ymax, L_Ymin rows of eq. (17) inherit the fix. Eqs. (16), (17) (X rows) and (19) are as
printed. mu_ij follow the 4 n_ij convention of :mod:`vs_mujoco.geometry.projection`.

Each feature has a *type* saying how it maps to pixels: ``x`` (u = fx X + cx), ``y``
(v = fy Y + cy), ``mu20``/``mu11``/``mu02`` (times fx^2, fx fy, fy^2), ``inv_m00`` (divided by
fx fy) and ``mu_mean`` (times fx fy, exact only for fx = fy).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from vs_mujoco.exceptions import InvalidArgumentError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.projection import Projection

__all__ = ["DEFAULT_KIND", "FEATURE_SETS", "KIND_NAMES", "KIND_TYPES", "FeatureLayout",
           "add_uniform_noise", "centroid_rows", "feature_kind", "feature_values",
           "interaction_matrix", "inv_area_row", "moment_rows"]

KIND_TYPES: dict[str, tuple[str, ...]] = {
    "circle": ("x", "y", "x", "y", "x", "y"),
    "sphere": ("x", "y", "inv_m00"),
    "moments": ("x", "y", "mu20", "mu11", "mu02"),
    "sphere_moments": ("x", "y", "mu_mean"),
}
KIND_NAMES: dict[str, tuple[str, ...]] = {
    "circle": ("Xbar", "Ybar", "Xmax", "Ymax", "Xmin", "Ymin"),
    "sphere": ("Xbar", "Ybar", "inv_m00"),
    "moments": ("Xbar", "Ybar", "mu20", "mu11", "mu02"),
    "sphere_moments": ("Xbar", "Ybar", "mu_mean"),
}
DEFAULT_KIND = {"circle": "circle", "sphere": "sphere"}
#: the feature sets a scene can choose (``[features]``): per target kind, the name in the scene
#: file -> the feature kind. The defaults are the paper's: eq. (13) for circles ("extremes")
#: and eq. (18) for spheres ("inv_m00"); "moments" are Table 1's moment vectors.
FEATURE_SETS: dict[str, dict[str, str]] = {
    "circle": {"extremes": "circle", "moments": "moments"},
    "sphere": {"inv_m00": "sphere", "moments": "sphere_moments"},
}


def feature_kind(target_kind: str, choice: str) -> str:
    """The feature kind of a target of ``target_kind`` (``circle`` or ``sphere``) under the
    scene's ``[features]`` choice for it (see :data:`FEATURE_SETS`).

    Raises:
        InvalidArgumentError: an unknown target kind or choice.
    """
    try:
        return FEATURE_SETS[target_kind][choice]
    except KeyError:
        known = FEATURE_SETS.get(target_kind, {})
        raise InvalidArgumentError(
            f"no feature set {choice!r} for a {target_kind}; known: "
            f"{', '.join(known) or 'none (target kinds: circle, sphere)'}") from None


def centroid_rows(p: Projection) -> np.ndarray:
    """L_Xbar and L_Ybar (2, 6), eq. (15) with the L_Ybar omega_x entry corrected."""
    e, (a, b, _c), iz = p.ellipse, p.plane, p.inv_z
    X, Y, m20, m11, m02 = e.xc, e.yc, e.mu20, e.mu11, e.mu02
    return np.array([
        [-iz, 0.0, X * iz + a * m20 + b * m11, X * Y + m11, -1.0 - X * X - m20, Y],
        [0.0, -iz, Y * iz + a * m11 + b * m02, 1.0 + Y * Y + m02, -X * Y - m11, -X],
    ])


def moment_rows(p: Projection) -> np.ndarray:
    """L_mu20, L_mu11, L_mu02 (3, 6), eq. (16)."""
    e, (a, b, c), iz = p.ellipse, p.plane, p.inv_z
    X, Y, m20, m11, m02 = e.xc, e.yc, e.mu20, e.mu11, e.mu02
    return np.array([
        [-2 * (a * m20 + b * m11), 0.0, 2 * (iz + a * X) * m20 + 2 * b * X * m11,
         2 * (Y * m20 + X * m11), -4 * m20 * X, 2 * m11],
        [-a * m11 - b * m02, -a * m20 - b * m11,
         a * Y * m20 + (3 * iz - c) * m11 + b * X * m02,
         3 * Y * m11 + X * m02, -Y * m20 - 3 * X * m11, m02 - m20],
        [0.0, -2 * (a * m11 + b * m02), 2 * (iz + b * Y) * m02 + 2 * a * Y * m11,
         4 * Y * m02, -2 * (Y * m11 + X * m02), -2 * m11],
    ])


def inv_area_row(p: Projection) -> np.ndarray:
    """L_{1/m00} (6,), eq. (19)."""
    e, (a, b, c), iz = p.ellipse, p.plane, p.inv_z
    return np.array([a, b, c - 3 * iz, -3 * e.yc, 3 * e.xc, 0.0]) / e.m00


def feature_values(p: Projection, kind: str) -> np.ndarray:
    """Feature vector of one target's projection (normalised coordinates)."""
    e = p.ellipse
    if kind == "circle":
        xmax, ymax, xmin, ymin = e.extremes
        return np.array([e.xc, e.yc, xmax, ymax, xmin, ymin])
    if kind == "sphere":
        return np.array([e.xc, e.yc, 1.0 / e.m00])
    if kind == "moments":
        return np.array([e.xc, e.yc, e.mu20, e.mu11, e.mu02])
    if kind == "sphere_moments":
        return np.array([e.xc, e.yc, 0.5 * (e.mu20 + e.mu02)])
    raise InvalidArgumentError(f"unknown feature kind {kind!r}; known: {', '.join(KIND_TYPES)}")


def interaction_matrix(p: Projection, kind: str) -> np.ndarray:
    """Interaction matrix (F, 6) of ``feature_values(p, kind)``."""
    Lc = centroid_rows(p)
    e = p.ellipse
    if kind == "circle":
        Lm = moment_rows(p)
        sx, sy = np.sqrt(e.mu20), np.sqrt(e.mu02)
        dx, dy = Lm[0] / (2 * sx), Lm[2] / (2 * sy)  # eq. (17)
        return np.vstack([Lc, Lc[0] + dx, Lc[1] + dy, Lc[0] - dx, Lc[1] - dy])
    if kind == "sphere":
        return np.vstack([Lc, inv_area_row(p)])
    if kind == "moments":
        return np.vstack([Lc, moment_rows(p)])
    if kind == "sphere_moments":
        Lm = moment_rows(p)
        return np.vstack([Lc, 0.5 * (Lm[0] + Lm[2])])
    raise InvalidArgumentError(f"unknown feature kind {kind!r}; known: {', '.join(KIND_TYPES)}")


@dataclass(frozen=True)
class FeatureLayout:
    """Which rows of a stacked feature vector belong to which target, and their types.

    Attributes:
        kinds: feature kind per target.
        types: (F,) pixel type of each row.
        names: (F,) ``"<target>.<feature>"`` of each row.
        target_index: (F,) index of the target of each row.
    """

    kinds: tuple[str, ...]
    types: tuple[str, ...]
    names: tuple[str, ...]
    target_index: np.ndarray

    @classmethod
    def build(cls, target_names: list[str] | tuple[str, ...],
              kinds: list[str] | tuple[str, ...]) -> FeatureLayout:
        """Layout for targets of the given names and feature kinds, in order."""
        types: list[str] = []
        names: list[str] = []
        idx: list[int] = []
        for i, (tn, k) in enumerate(zip(target_names, kinds, strict=True)):
            types += KIND_TYPES[k]
            names += [f"{tn}.{n}" for n in KIND_NAMES[k]]
            idx += [i] * len(KIND_TYPES[k])
        return cls(tuple(kinds), tuple(types), tuple(names), np.array(idx))

    @property
    def size(self) -> int:
        """Number of rows F."""
        return len(self.types)

    def _scale_offset(self, intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
        return _scale_offset(self.types, intr.fx, intr.fy, intr.cx, intr.cy)

    def to_pixels(self, s: np.ndarray, intr: Intrinsics) -> np.ndarray:
        """Normalised feature values (..., F) -> pixel units (..., F)."""
        scale, offset = self._scale_offset(intr)
        return np.asarray(s) * scale + offset

    def to_normalised(self, s_px: np.ndarray, intr: Intrinsics) -> np.ndarray:
        """Pixel-unit feature values (..., F) -> normalised (..., F)."""
        scale, offset = self._scale_offset(intr)
        return (np.asarray(s_px) - offset) / scale

    @functools.cached_property
    def _rows(self) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int, int]]]:
        """The rows of ``inv_m00``, of the square-rooted moments (``mu20``, ``mu02``,
        ``mu_mean``), and each target's (mu11, mu20, mu02) rows (read-only arrays)."""
        types = self.types
        inv = np.array([j for j, t in enumerate(types) if t == "inv_m00"], dtype=int)
        sq = np.array([j for j, t in enumerate(types) if t in ("mu20", "mu02", "mu_mean")],
                      dtype=int)
        for a in (inv, sq):
            a.flags.writeable = False
        mu11 = []
        for j, t in enumerate(types):
            if t == "mu11":
                cols = {types[k]: int(k)
                        for k in np.flatnonzero(self.target_index == self.target_index[j])}
                mu11.append((j, cols["mu20"], cols["mu02"]))
        return inv, sq, mu11

    def pixel_lengths(self, s_px: np.ndarray) -> np.ndarray:
        """Each feature as a length in px: positions as they are, ``inv_m00`` as the radius of
        the disc of the same area ``1/sqrt(pi inv_m00)``, ``mu20``, ``mu02`` and ``mu_mean`` as
        ``sqrt(mu)`` (a semi-extent), ``mu11`` as ``mu11 / (2 n)`` with ``n = sqrt((mu20 +
        mu02) / 2)`` of the same target (the change of a semi-extent that the same change of
        mu20 would give at mu20 = n^2; a signed square root would have an infinite slope at
        mu11 = 0, the image of a circle seen face-on). Differences of these are the pixel
        errors that thresholds and noise apply to."""
        s_px = np.asarray(s_px, dtype=float)
        inv, sq, mu11 = self._rows
        out = s_px.copy()
        out[..., inv] = 1.0 / np.sqrt(np.pi * s_px[..., inv])
        out[..., sq] = np.sqrt(s_px[..., sq])
        for j, a, b in mu11:
            out[..., j] = s_px[..., j] / (2.0 * np.sqrt(0.5 * (s_px[..., a] + s_px[..., b])))
        return out

    def from_pixel_lengths(self, ell: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`pixel_lengths`."""
        ell = np.asarray(ell, dtype=float)
        inv, sq, mu11 = self._rows
        out = ell.copy()
        for j in inv:  # powers one column at a time: the same arithmetic as a 0-d array's
            out[..., j] = 1.0 / (np.pi * ell[..., j] ** 2)
        for j in sq:
            out[..., j] = ell[..., j] ** 2
        for j, a, b in mu11:
            out[..., j] = ell[..., j] * 2.0 * np.sqrt(0.5 * (out[..., a] + out[..., b]))
        return out

    def pixel_length_jacobian(self, s: np.ndarray, intr: Intrinsics) -> np.ndarray:
        """d(pixel length)/d(normalised feature) (F, F) at the normalised features s (F,),
        the matrix that turns an interaction matrix into one in px: ``d ell / dt = J @ L @
        twist``. Diagonal except for ``mu11``'s row (its length depends on mu20 and mu02)."""
        scale, _ = self._scale_offset(intr)
        s_px = self.to_pixels(s, intr)
        inv, sq, mu11 = self._rows
        g = np.ones(self.size)
        for j in inv:  # a scalar power (an array's may round differently)
            g[j] = -0.5 / np.sqrt(np.pi) * s_px[j] ** -1.5
        g[sq] = 0.5 / np.sqrt(np.maximum(s_px[sq], 1e-300))
        J = np.diag(g)
        for j, a, b in mu11:
            n = np.sqrt(max(0.5 * (s_px[a] + s_px[b]), 1e-300))
            J[j, j] = 0.5 / n
            J[j, a] = J[j, b] = -s_px[j] / (8.0 * n**3)
        return J * scale[None, :]

    def pixel_error(self, s: np.ndarray, s_ref: np.ndarray, intr: Intrinsics) -> np.ndarray:
        """Per-feature error in px between two normalised feature vectors (signed, (..., F))."""
        return (self.pixel_lengths(self.to_pixels(s, intr))
                - self.pixel_lengths(self.to_pixels(s_ref, intr)))


@functools.lru_cache(maxsize=64)
def _scale_offset(types: tuple[str, ...], fx: float, fy: float, cx: float, cy: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The (F,) scale and offset from normalised to pixel units of rows of ``types``
    (read-only arrays, shared between calls)."""
    scale = {"x": fx, "y": fy, "mu20": fx**2, "mu11": fx * fy, "mu02": fy**2,
             "inv_m00": 1.0 / (fx * fy), "mu_mean": fx * fy}
    offset = {"x": cx, "y": cy}
    out = (np.array([scale[t] for t in types]), np.array([offset.get(t, 0.0) for t in types]))
    for a in out:
        a.flags.writeable = False
    return out


def add_uniform_noise(s: np.ndarray, layout: FeatureLayout, intr: Intrinsics, a_px: float,
                      rng: np.random.Generator) -> np.ndarray:
    """The paper's noise model (Sect. 5): uniform noise in [-a, a] px on each feature.

    The noise is added to each feature's pixel length (:meth:`FeatureLayout.pixel_lengths`):
    positions in px, the area through its equivalent radius. Input and output normalised.
    """
    if a_px <= 0:
        return np.array(s, dtype=float)
    ell = layout.pixel_lengths(layout.to_pixels(s, intr))
    ell = ell + rng.uniform(-a_px, a_px, size=ell.shape)
    return layout.to_normalised(layout.from_pixel_lengths(ell), intr)
