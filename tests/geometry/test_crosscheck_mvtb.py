"""The circle interaction matrices cross-checked against a peer implementation:
machinevision-toolbox-python's ``CentralCamera.visjac_e`` (the optional ``crosscheck``
install, ``scripts/install_crosscheck.sh``; skipped without it).

``visjac_e(E, plane)`` gives the (5, 6) interaction matrix of the coefficients E0..E4 of the
conic ``X^2 + E0 Y^2 - 2 E1 XY + 2 E2 X + 2 E3 Y + E4 = 0`` (normalised coordinates, as its
docstring writes it) for the plane ``A x + B y + C z + D = 0`` of the target (camera frame)
and the camera twist ``[v, omega]`` in the camera frame, the project's convention. It reads
no intrinsics. The project's features follow from E by the conversion
``conic -> ellipse_from_conic -> feature_values``, so the toolbox's matrix in the project's
features is ``d(features)/dE @ L_E`` (chain rule; ``d(features)/dE`` analytic, itself checked
against central differences).

As shipped (version 2.4.1) the toolbox's matrix is wrong; :func:`toolbox_conic_matrix` with
all of :data:`CORRECTIONS` is its expression corrected, and agrees with
:func:`vs_mujoco.geometry.features.interaction_matrix` and with finite differences of the
projection under exactly integrated twists. ``scripts/crosscheck_mvtb.py`` prints the
per-row errors.
"""

from __future__ import annotations

import numpy as np
import pytest

mvtb = pytest.importorskip("machinevisiontoolbox")

from brute_force import central_difference, numeric_interaction, random_circle  # noqa: E402

from vs_mujoco.geometry.features import feature_values, interaction_matrix  # noqa: E402
from vs_mujoco.geometry.projection import (  # noqa: E402
    Ellipse,
    Projection,
    ellipse_from_conic,
    project_circle,
)

#: the toolbox's camera; visjac_e uses none of its parameters (E and the plane carry all)
CAMERA = mvtb.CentralCamera()
#: the corrections to visjac_e's expression, each checked by test_each_correction_is_needed
CORRECTIONS = ("xy_sign", "translation_scale", "e1_rotation_sign")
#: the feature sets of a circle (vs_mujoco.geometry.features): extremes and moments
KINDS = ("circle", "moments")


def toolbox_coefficients(conic: np.ndarray) -> np.ndarray:
    """(5,) E0..E4 of the toolbox's documented conic from the project's K0..K5 (eq. 6)."""
    K0, K1, K2, K3, K4, K5 = conic
    return np.array([K1, -K2, K3, K4, K5]) / K0


def project_conic(E: np.ndarray) -> np.ndarray:
    """(6,) K0..K5 (eq. 6, K0 = 1) of the toolbox's documented conic E0..E4."""
    return np.array([1.0, E[0], -E[1], E[2], E[3], E[4]])


def toolbox_plane(p: Projection) -> np.ndarray:
    """(4,) A, B, C, D of the projection's plane for visjac_e: ``1/z = a X + b Y + c`` is the
    plane ``a x + b y + c z - 1 = 0`` (visjac_e reads ``-A/D, -B/D, -C/D``)."""
    return np.array([*p.plane, -1.0])


def toolbox_conic_matrix(E: np.ndarray, plane: np.ndarray,
                         corrections: tuple[str, ...] = CORRECTIONS) -> np.ndarray:
    """(5, 6) d(E0..E4)/d[v, omega] from the toolbox's visjac_e with the named corrections
    applied; ``corrections=()`` is the toolbox as shipped."""
    unknown = set(corrections) - set(CORRECTIONS)
    assert not unknown, unknown
    E = np.asarray(E, dtype=float)
    if "xy_sign" in corrections:
        # 1. The expression is written for the conic with +2 E1 XY, not the documented
        # -2 E1 XY (e.g. its dE0/d omega_z = -2 E1 (E0 + 1), while rotating the documented
        # conic about the optical axis gives +2 E1 (E0 + 1)): evaluate it at -E1 and negate
        # its E1 row, the rate of -E1.
        L = CAMERA.visjac_e(E * [1, -1, 1, 1, 1], plane)
        L[1] = -L[1]
    else:
        L = CAMERA.visjac_e(E, plane)
    if "translation_scale" in corrections:
        # 2. visjac_e ends with L @ diag(0.5, 0.5, 0.5, 1, 1, 1) ("not sure why..."): the
        # translational columns are half their value; undo the factor.
        L = L @ np.diag([2.0, 2.0, 2.0, 1.0, 1.0, 1.0])
    if "e1_rotation_sign" in corrections:
        # 3. The omega_x and omega_y entries of the E1 row have the wrong sign (in either
        # sign convention of E1: negating the row commutes with this).
        L[1, 3:5] = -L[1, 3:5]
    return L


def features_of_coefficients(E: np.ndarray, kind: str) -> np.ndarray:
    """(F,) the project's features of a circle's ellipse given by the toolbox's E0..E4."""
    k = project_conic(E)
    # feature_values reads only the ellipse: the plane and 1/z are not used
    return feature_values(Projection(k, ellipse_from_conic(k), np.zeros(3), 0.0), kind)


#: d(K0..K5)/d(E0..E4) of project_conic (6, 5)
DK_DE = np.array([[0, 0, 0, 0, 0], [1, 0, 0, 0, 0], [0, -1, 0, 0, 0], [0, 0, 1, 0, 0],
                  [0, 0, 0, 1, 0], [0, 0, 0, 0, 1]], dtype=float)


def conversion_jacobian(E: np.ndarray, kind: str) -> np.ndarray:
    """(F, 5) d(features)/d(E0..E4), analytic: with the conic's blocks Q = [[K0, K2], [K2,
    K1]], l = (K3, K4), the centroid c = -Q^-1 l, v = -l . c - K5 and the shape matrix
    M = v Q^-1 (ellipse_from_conic), a change dK gives dc = -Q^-1 (dQ c + dl),
    dv = -2 dl . c - c^T dQ c - dK5 and dM = dv Q^-1 - v Q^-1 dQ Q^-1; the extremes are
    c +- sqrt(diag M). (Central differences of the conversion are not used: it subtracts
    numbers of size |c|^2 to get M ~ B^2, and their rounding swamps steps small enough for
    small ellipses far off-axis.)"""
    K = project_conic(E)
    Q, lin = np.array([[K[0], K[2]], [K[2], K[1]]]), K[3:5]
    Qi = np.linalg.inv(Q)
    c = -Qi @ lin
    v = -lin @ c - K[5]
    cols = []
    for dK in DK_DE.T:
        dQ, dl = np.array([[dK[0], dK[2]], [dK[2], dK[1]]]), dK[3:5]
        dc = -Qi @ (dQ @ c + dl)
        dv = -2.0 * dl @ c - c @ dQ @ c - dK[5]
        dM = dv * Qi - v * Qi @ dQ @ Qi
        if kind == "moments":
            cols.append([dc[0], dc[1], dM[0, 0], dM[0, 1], dM[1, 1]])
        else:  # "circle": Xbar, Ybar, Xmax, Ymax, Xmin, Ymin
            dsx = dM[0, 0] / (2 * np.sqrt(v * Qi[0, 0]))
            dsy = dM[1, 1] / (2 * np.sqrt(v * Qi[1, 1]))
            cols.append([dc[0], dc[1], dc[0] + dsx, dc[1] + dsy, dc[0] - dsx, dc[1] - dsy])
    return np.array(cols).T


def toolbox_feature_matrix(p: Projection, kind: str,
                           corrections: tuple[str, ...] = CORRECTIONS) -> np.ndarray:
    """(F, 6) the toolbox's interaction matrix of the project's features of kind ``kind``:
    ``d(features)/dE @ L_E`` at the projection ``p`` of a circle."""
    E = toolbox_coefficients(p.conic)
    return conversion_jacobian(E, kind) @ toolbox_conic_matrix(E, toolbox_plane(p),
                                                               corrections)


def row_errors(L: np.ndarray, L_ref: np.ndarray) -> np.ndarray:
    """(F,) each row's largest difference relative to the reference row's largest entry."""
    return np.abs(L - L_ref).max(axis=1) / np.abs(L_ref).max(axis=1)


def moved_circle(c: np.ndarray, n: np.ndarray, r: float):
    """The projection of a camera-frame circle seen from the camera moved by (R, t)
    (points P -> R^T (P - t), normals n -> R^T n), as a function of (R, t)."""
    return lambda R, t: project_circle(R.T @ (c - t), R.T @ n, r)


def circles(n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """n random circles in front of the camera (every fourth strongly oblique)."""
    rng = np.random.default_rng(seed)
    return [random_circle(rng, oblique=i % 4 == 0) for i in range(n)]


def conic_errors(corrections: tuple[str, ...], n: int, seed: int) -> np.ndarray:
    """(n, 5) per-row relative errors of :func:`toolbox_conic_matrix` with ``corrections``
    against central finite differences of E0..E4 under exactly integrated twists, on the
    circles of :func:`circles`."""
    out = []
    for c, nrm, r in circles(n, seed):
        p, moved = project_circle(c, nrm, r), moved_circle(c, nrm, r)
        fd = numeric_interaction(lambda R, t, m=moved: toolbox_coefficients(m(R, t).conic))
        L = toolbox_conic_matrix(toolbox_coefficients(p.conic), toolbox_plane(p), corrections)
        out.append(row_errors(L, fd))
    return np.array(out)


def crosscheck(n: int = 20, seed: int = 0) -> dict[str, dict[str, np.ndarray]]:
    """Per-row relative errors against central finite differences under exactly integrated
    twists, on ``n`` random circles: ``{kind: {"shipped" | "corrected" | "project":
    (n, F)}}`` for the two feature kinds, and ``{"conic": {"shipped" | "corrected": (n, 5)}}``
    for the toolbox's own rows (E0..E4, no conversion)."""
    out: dict[str, dict[str, list[np.ndarray]]] = {
        k: {"shipped": [], "corrected": [], "project": []} for k in KINDS}
    for c, nrm, r in circles(n, seed):
        p, moved = project_circle(c, nrm, r), moved_circle(c, nrm, r)
        for kind in KINDS:
            fd = numeric_interaction(lambda R, t, k=kind, m=moved: feature_values(m(R, t), k))
            errs = out[kind]
            errs["shipped"].append(row_errors(toolbox_feature_matrix(p, kind, ()), fd))
            errs["corrected"].append(row_errors(toolbox_feature_matrix(p, kind), fd))
            errs["project"].append(row_errors(interaction_matrix(p, kind), fd))
    res = {k: {m: np.array(v) for m, v in d.items()} for k, d in out.items()}
    res["conic"] = {"shipped": conic_errors((), n, seed),
                    "corrected": conic_errors(CORRECTIONS, n, seed)}
    return res


def agreement(kind: str, n: int, seed: int) -> np.ndarray:
    """(n, F) per-row relative differences of the corrected toolbox's matrix from
    ``interaction_matrix(p, kind)`` on the circles of :func:`circles`."""
    out = []
    for c, nrm, r in circles(n, seed):
        p = project_circle(c, nrm, r)
        out.append(row_errors(toolbox_feature_matrix(p, kind), interaction_matrix(p, kind)))
    return np.array(out)


def coefficients_of_ellipse(e: Ellipse) -> np.ndarray:
    """(5,) the toolbox's E0..E4 of an ellipse ``(p - c)^T M^-1 (p - c) = 1``."""
    Q = np.linalg.inv(e.shape_matrix)
    q = Q @ e.centroid
    return toolbox_coefficients(np.array([Q[0, 0], Q[1, 1], Q[0, 1], -q[0], -q[1],
                                          e.centroid @ q - 1.0]))


@pytest.fixture(scope="module")
def errors() -> dict[str, dict[str, np.ndarray]]:
    return crosscheck(20, 0)


#: the reference's accuracy, as in tests/geometry/test_features.py: Richardson central
#: differences of twist step 1e-4; measured up to 5e-7 on the moment rows here (their
#: features are computed with the cancellation described in conversion_jacobian), 4e-9 on
#: the others
FD_TOLERANCE = 1e-5
#: the corrected toolbox, through the analytic conversion, and the project's matrices are
#: both exact: they differ by rounding, amplified by the conversion's cancellation (|c|^2 /
#: B^2, up to about 1e5 on these circles, times 1e-16). Measured up to 6e-11; asserted 1e-9.
#: The toolbox's own rows against finite differences of E (no cancellation): measured up to
#: 7e-12, asserted the same.
AGREEMENT = 1e-9


@pytest.mark.parametrize("kind", KINDS)
def test_conversion_jacobian_matches_central_differences(kind):
    """d(features)/dE against Richardson central differences (step 1e-5: error O(h^4) plus
    rounding 1e-16 / h) on 20 ellipses near the axis (|c| <= 0.1, semi-axes 0.05-0.2), where
    the conversion has no cancellation to speak of: measured up to 3e-12, asserted 1e-9."""
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(20):
        (x, y), (b, a) = rng.uniform(-0.1, 0.1, 2), np.sort(rng.uniform(0.05, 0.2, 2))
        E = coefficients_of_ellipse(Ellipse.from_axes(x, y, a, b, rng.uniform(0, np.pi),
                                                      "normalised"))
        Jn = central_difference(lambda e: features_of_coefficients(e, kind), E, 1e-5,
                                richardson=True)
        worst = max(worst, row_errors(conversion_jacobian(E, kind), Jn).max())
    assert worst <= 1e-9


@pytest.mark.parametrize("kind", KINDS)
def test_corrected_toolbox_agrees_with_the_projects_interaction_matrix(kind):
    """Every row of d(features)/dE @ (visjac_e corrected) equals interaction_matrix's, on 20
    random circles."""
    assert agreement(kind, 20, 0).max() <= AGREEMENT


@pytest.mark.parametrize("kind", KINDS)
def test_corrected_toolbox_and_project_match_finite_differences(errors, kind):
    assert errors[kind]["corrected"].max() <= FD_TOLERANCE
    assert errors[kind]["project"].max() <= FD_TOLERANCE


def test_corrected_conic_rows_match_finite_differences(errors):
    """The toolbox's own rows (E0..E4), corrected, against finite differences of the conic's
    coefficients under the twist: the comparison without the conversion."""
    assert errors["conic"]["corrected"].max() <= AGREEMENT


@pytest.mark.parametrize("kind", [*KINDS, "conic"])
def test_toolbox_as_shipped_disagrees_on_every_row(errors, kind):
    """visjac_e as shipped is off on every row of every circle (measured: by at least 19 %;
    on every circle some row by at least 87 %): the corrections are needed."""
    assert errors[kind]["shipped"].min() > 0.15
    assert errors[kind]["shipped"].max(axis=1).min() > 0.5


@pytest.mark.parametrize("left_out", CORRECTIONS)
def test_each_correction_is_needed(left_out):
    """Leaving any one correction out, every circle has a row of E0..E4 off by more than 1 %
    (measured: at least 6 %), against 1e-11 with all three."""
    kept = tuple(c for c in CORRECTIONS if c != left_out)
    assert conic_errors(kept, 20, 0).max(axis=1).min() > 0.01
