"""Scene families for the sweep: scenes built so that the plan has to matter.

Every family draws an initial arm configuration near a paper scene's, builds the targets and
the desired camera in the initial camera frame F0, and is then validated like the random
scenes (:func:`vs_mujoco.studies.random_scenes.write_valid_scene`: the loader, reachability, the
planner's margins at both ends with room to spare, both ends outside the singular region,
every target cleanly extracted from the rendered images at both ends) and, for the three
hard families, by :func:`vs_mujoco.studies.family_checks.family_check`: both ends outside the
controller's avoidance region, a desired view that fixes its own pose, an arm that can carry
the camera along the straight path between the two views, and the family's own property,
computed on the unplanned straight path (b = d = 0) between the *true* ends with the
analytic projection through the true K:

* ``easy``: :func:`vs_mujoco.studies.random_scenes.random_scene`.
* ``fov`` (spheres): the straight path takes a target at least ``FOV_OUT_PX`` out of the image
  while both end views keep every target at least ``FOV_IN_PX`` inside. The desired camera
  looks back at the targets rolled by 130-170 degrees, 25-40 cm away: the straight path's
  middle view is turned across the image corners. One sphere is then *placed* where both end
  views see it and the middle view does not: on a viewing ray of the middle view beyond its
  border and at least ``FLOOR_CLEARANCE_M`` above the floor (the best of ``FOV_CANDIDATES``
  such points by the smaller end margin, refined by a shrinking random search).
* ``occlusion`` (spheres): two sphere images overlap by at least ``OVERLAP_PX`` somewhere on
  the straight path (one must move that far to clear the other:
  :func:`vs_mujoco.geometry.projection.ellipse_gap_px`) while all are apart at both ends. The two
  spheres are placed on one viewing ray of the middle view (one behind the other), the
  parallax of a 25-40 cm displacement separating them at the ends (the best of
  ``OCCLUSION_CANDIDATES`` rays and depths by the smaller end gap).
* ``rotation`` (spheres or circles): a rotation of 90-170 degrees about the optical axis,
  with at most 8 cm of translation: the case where classical IBVS retreats the camera
  (Chaumette 1998). The targets are kept near the image centre so that any roll keeps them in
  view.

The spheres the fov and occlusion families do not place for their property (the fov family's
two near the centroid, the occlusion family's third) are placed for the estimate: the
best-posed of ``CONDITION_CANDIDATES`` draws
(:func:`~vs_mujoco.studies.family_checks.desired_sigma_t`, in view and apart at both ends), so
that a run tests the plan and not the estimate. The rotation family's are not (placed so, they
would spread across the disc they are drawn in, and the family is the compact case): its
check refuses the ill-posed draws.

The same (family, kind, seed, resolution) always gives the same file.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from vs_mujoco.exceptions import InvalidArgumentError, ProjectionError, SceneError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.frames import make_transform
from vs_mujoco.geometry.path import PolynomialPath
from vs_mujoco.geometry.primitives import Sphere
from vs_mujoco.geometry.projection import ellipse_gap_px
from vs_mujoco.geometry.targets import project_targets
from vs_mujoco.scene.robots import DEFAULT_ROBOT, RobotDescription
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.studies.family_checks import (
    END_GAP_PX,
    FOV_IN_PX,
    FOV_OUT_PX,
    OVERLAP_PX,
    desired_sigma_t,
    family_check,
)
from vs_mujoco.studies.random_scenes import (
    default_kinematics,
    generated_intrinsics,
    initial_configuration,
    look_at_rotation,
    random_scene,
    scene_draw,
    write_valid_scene,
)

__all__ = ["FAMILIES", "KINDS", "check_family", "family_scene", "scene_name",
           "sphere_fov_margin_px"]

FAMILIES = ("easy", "fov", "occlusion", "rotation")
#: family -> the kinds of scene it builds
KINDS = {"easy": ("spheres", "circles"), "fov": ("spheres",), "occlusion": ("spheres",),
         "rotation": ("spheres", "circles")}
FOV_CANDIDATES = 400
FOV_REFINE = 150
#: the placed sphere clears the floor (z = 0) by at least this [m]
FLOOR_CLEARANCE_M = 0.01
OCCLUSION_CANDIDATES = 300
#: candidate placements of the targets that are free (all but the fov family's lost sphere and
#: the occlusion family's pair) compared by :func:`desired_sigma_t`
CONDITION_CANDIDATES = 30
#: half-extents [m] of the box about the targets' centroid they are placed in
FOV_SPREAD_M = np.array([0.05, 0.04, 0.05])
OCCLUSION_SPREAD_M = np.array([0.08, 0.06, 0.06])


def scene_name(family: str, kind: str, seed: int) -> str:
    """The scene's file stem: ``<kind>_<seed>`` for easy scenes (as the random scenes),
    ``<family>_<kind>_<seed>`` for the others."""
    return f"{kind}_{seed:05d}" if family == "easy" else f"{family}_{kind}_{seed:05d}"


def _sphere(rng: np.random.Generator, c: np.ndarray) -> dict:
    """A sphere (dict) centred at ``c`` (3,) with a random radius of 2.5-3.5 cm."""
    return {"kind": "sphere", "center": np.asarray(c, float), "radius": rng.uniform(0.025, 0.035)}


def sphere_fov_margin_px(P: np.ndarray, r: float, T: np.ndarray, intr: Intrinsics) -> float:
    """FOV margin [px] of a sphere (centre P (3,), radius r [m]) seen by the camera at T
    (4, 4), both in one frame, through ``intr`` (``targets.fov_margin_px`` of its projection,
    in closed form: the image's extreme x are the tangent planes through the camera centre
    that contain the image's y direction, ``(ox - x oz)^2 = r^2 (1 + x^2)``, and likewise in
    y); -1e3 where the sphere is not wholly in front of the camera. Much cheaper than
    building the projection (the generators call it tens of thousands of times per
    scene)."""
    R, t = T[:3, :3], T[:3, 3]
    o = R.T @ (np.asarray(P, dtype=float) - t)
    ox, oy, oz = float(o[0]), float(o[1]), float(o[2])
    if ox * ox + oy * oy + oz * oz <= r * r or oz <= r + 1e-9:
        return -1e3
    d = oz * oz - r * r
    sx = r * np.sqrt(ox * ox + d)
    sy = r * np.sqrt(oy * oy + d)
    umin = intr.fx * (ox * oz - sx) / d + intr.cx
    umax = intr.fx * (ox * oz + sx) / d + intr.cx
    vmin = intr.fy * (oy * oz - sy) / d + intr.cy
    vmax = intr.fy * (oy * oz + sy) / d + intr.cy
    return float(min(umin + 0.5, intr.width - 0.5 - umax, vmin + 0.5, intr.height - 0.5 - vmax))


def _gap(a: dict, b: dict, T: np.ndarray, intr: Intrinsics) -> float:
    """:func:`~vs_mujoco.geometry.projection.ellipse_gap_px` of spheres ``a`` and ``b``
    (dicts) seen from ``T`` (4, 4) through ``intr``; -1e3 where one has no image."""
    try:
        pa, pb = project_targets([Sphere("a", a["center"], a["radius"], (1, 0, 0)),
                                  Sphere("b", b["center"], b["radius"], (0, 1, 0))], T)
    except ProjectionError:
        return -1e3
    return ellipse_gap_px(pa.ellipse.to_pixels(intr), pb.ellipse.to_pixels(intr))


def _looking_back(rng: np.random.Generator, centroid: np.ndarray, dist: tuple[float, float],
                  roll: float) -> np.ndarray:
    """A desired camera T_cd (4, 4) in F0 moved by a random vector of length in ``dist`` and
    looking back at ``centroid``, rolled by ``roll`` [rad]."""
    d = rng.normal(size=3)
    d *= rng.uniform(*dist) / np.linalg.norm(d)
    return make_transform(look_at_rotation(centroid - d, roll), d)


def _near_centre(rng: np.random.Generator, centroid: np.ndarray, avoid: list[dict],
                 spread: np.ndarray) -> dict:
    """A sphere near ``centroid`` at least 2 cm clear of the spheres in ``avoid``."""
    for _ in range(100):
        s = _sphere(rng, centroid + rng.uniform(-1, 1, 3) * spread)
        if all(np.linalg.norm(s["center"] - a["center"]) > s["radius"] + a["radius"] + 0.02
               for a in avoid):
            return s
    raise SceneError("<family>", "targets", "no room for another sphere")


def _apart(spheres: list[dict], first_new: int, poses: tuple[np.ndarray, ...],
           intr: Intrinsics) -> bool:
    """Whether the images of the spheres from index ``first_new`` on are ``END_GAP_PX`` apart
    from every other sphere's in each view of ``poses`` ((4, 4) in F0)."""
    return all(_gap(spheres[a], spheres[b], T, intr) >= END_GAP_PX
               for a in range(first_new, len(spheres)) for b in range(a) for T in poses)


def _well_posed(spheres: list[dict], n: int, rng: np.random.Generator, centroid: np.ndarray,
                spread: np.ndarray, T0: np.ndarray, T_cd: np.ndarray,
                intr: Intrinsics) -> list[dict]:
    """``spheres`` and ``n`` more near ``centroid`` (:func:`_near_centre`, within ``spread``),
    placed so that the desired view fixes its pose best: of ``CONDITION_CANDIDATES`` draws
    that keep the new spheres ``FOV_IN_PX + 5`` px inside both end views (T0, T_cd (4, 4) in
    F0) and their images ``END_GAP_PX`` apart from the other spheres' there, the one with the
    smallest :func:`desired_sigma_t` (the first draw if none does: validation decides).
    Without the gap, the best-posed draws are often spheres one behind the other, which the
    loader refuses as occluded.

    Raises:
        SceneError: no room for the spheres in any draw."""
    best, best_sigma = None, np.inf
    for _ in range(CONDITION_CANDIDATES):
        cand = list(spheres)
        try:
            for _ in range(n):
                cand.append(_near_centre(rng, centroid, cand, spread))
        except SceneError:
            continue
        best = best or cand
        if any(sphere_fov_margin_px(t["center"], t["radius"], T, intr) < FOV_IN_PX + 5.0
               for t in cand[len(spheres):] for T in (T0, T_cd)):
            continue
        sigma = desired_sigma_t(cand, T_cd, intr)
        if sigma < best_sigma and _apart(cand, len(spheres), (T0, T_cd), intr):
            best, best_sigma = cand, sigma
    if best is None:
        raise SceneError("<family>", "targets", "no room for the spheres near the centroid")
    return best


def _lost_point(rng: np.random.Generator, r: float, poses: tuple[np.ndarray, ...],
                intr: Intrinsics, above_floor: Callable[[np.ndarray], bool]
                ) -> tuple[np.ndarray | None, float]:
    """Of ``FOV_CANDIDATES`` centres (3,) in F0 of a sphere of radius ``r`` beyond a border of
    the middle view (``poses``: the initial, middle and desired camera (4, 4) in F0), at
    least ``FOV_OUT_PX`` out of it and ``above_floor``, the one with the largest smaller FOV
    margin at both ends, and that margin [px] (None, -inf: none)."""
    T0, Tm, T1 = poses
    best, best_end = None, -np.inf
    for _ in range(FOV_CANDIDATES):
        # a point beyond a border of the middle view, at depth z in it
        side, z = int(rng.integers(4)), rng.uniform(0.15, 0.6)
        out = FOV_OUT_PX + 1.2 * intr.fx * r / z + 5.0
        u, v = rng.uniform(0, intr.width), rng.uniform(0, intr.height)
        u = {0: -0.5 - out, 1: intr.width - 0.5 + out}.get(side, u)
        v = {2: -0.5 - out, 3: intr.height - 0.5 + out}.get(side, v)
        P = Tm[:3, :3] @ np.array([(u - intr.cx) / intr.fx * z, (v - intr.cy) / intr.fy * z,
                                   z]) + Tm[:3, 3]
        if sphere_fov_margin_px(P, r, Tm, intr) > -FOV_OUT_PX or not above_floor(P):
            continue
        end = min(sphere_fov_margin_px(P, r, T0, intr), sphere_fov_margin_px(P, r, T1, intr))
        if end > best_end:
            best, best_end = P, end
    return best, best_end


def _refine_lost_point(rng: np.random.Generator, best: np.ndarray, best_end: float, r: float,
                       poses: tuple[np.ndarray, ...], intr: Intrinsics,
                       above_floor: Callable[[np.ndarray], bool]) -> tuple[np.ndarray, float]:
    """:func:`_lost_point`'s ``best`` (with its end margin ``best_end`` [px]) refined by a
    shrinking random search of ``FOV_REFINE`` steps; the middle view must still lose it."""
    T0, Tm, T1 = poses
    step = 0.03
    for _ in range(FOV_REFINE):
        P = best + rng.normal(size=3) * step
        if sphere_fov_margin_px(P, r, Tm, intr) <= -FOV_OUT_PX - 5.0 and above_floor(P):
            end = min(sphere_fov_margin_px(P, r, T0, intr), sphere_fov_margin_px(P, r, T1, intr))
            if end > best_end:
                best, best_end = P, end
                continue
        step *= 0.98
    return best, best_end


def _draw_fov(rng: np.random.Generator, kin: Kinematics, intr: Intrinsics) -> dict:
    """A draw of the fov family (see the module docstring).

    Raises:
        SceneError: no point seen at both ends and lost mid-path, or no room for the others."""
    q0, T_wc = initial_configuration(rng, kin)
    centroid = np.array([rng.uniform(-0.04, 0.04), rng.uniform(-0.03, 0.03),
                         rng.uniform(0.4, 0.55)])
    roll = rng.choice([-1.0, 1.0]) * np.deg2rad(rng.uniform(130.0, 170.0))
    T_cd = _looking_back(rng, centroid, (0.25, 0.4), roll)
    path = PolynomialPath(T_cd, 2, 2)
    T0, Tm, T1 = path.poses(np.array([0.0, 0.5, 1.0]))
    r = rng.uniform(0.025, 0.035)

    def above_floor(P: np.ndarray) -> bool:  # P in the initial camera frame
        return float(T_wc[2, :3] @ P + T_wc[2, 3]) >= r + FLOOR_CLEARANCE_M

    poses = (T0, Tm, T1)
    best, best_end = _lost_point(rng, r, poses, intr, above_floor)
    if best is not None:
        best, best_end = _refine_lost_point(rng, best, best_end, r, poses, intr, above_floor)
    if best is None or best_end < FOV_IN_PX + 5.0:
        raise SceneError("<fov>", "targets", "no point seen at both ends and not mid-path")
    lost = {"kind": "sphere", "center": best, "radius": r}
    return scene_draw(q0, T_wc, _well_posed([lost], 2, rng, centroid, FOV_SPREAD_M, T0, T_cd,
                                            intr), T_cd)


def _draw_occlusion(rng: np.random.Generator, kin: Kinematics, intr: Intrinsics) -> dict:
    """A draw of the occlusion family (see the module docstring).

    Raises:
        SceneError: no pair apart at both ends and overlapping mid-path, or no room for the
            third sphere."""
    q0, T_wc = initial_configuration(rng, kin)
    centroid = np.array([rng.uniform(-0.04, 0.04), rng.uniform(-0.03, 0.03),
                         rng.uniform(0.4, 0.55)])
    T_cd = _looking_back(rng, centroid, (0.3, 0.4), rng.uniform(-0.5, 0.5))
    T0, Tm, T1 = PolynomialPath(T_cd, 2, 2).poses(np.array([0.0, 0.5, 1.0]))
    best, best_gap = None, -np.inf
    for _ in range(OCCLUSION_CANDIDATES):
        u = intr.cx + rng.uniform(-0.3, 0.3) * intr.width
        v = intr.cy + rng.uniform(-0.3, 0.3) * intr.height
        ray = Tm[:3, :3] @ np.array([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, 1.0])
        za = rng.uniform(0.18, 0.35)
        zb = za + rng.uniform(0.15, 0.35)
        a = {"kind": "sphere", "center": Tm[:3, 3] + za * ray, "radius": rng.uniform(0.018, 0.028)}
        b = {"kind": "sphere", "center": Tm[:3, 3] + zb * ray, "radius": rng.uniform(0.022, 0.035)}
        if np.linalg.norm(a["center"] - b["center"]) < a["radius"] + b["radius"] + 0.02:
            continue
        # end = min(both ends' gaps, the four FOV margins); the cheap terms first, and a
        # candidate is dropped as soon as one term shows it cannot beat the best (the same
        # choice as computing every term, at a fraction of the image gaps)
        end = min(sphere_fov_margin_px(s["center"], s["radius"], T, intr) - FOV_IN_PX
                  for s in (a, b) for T in (T0, T1))
        if end <= best_gap or _gap(a, b, Tm, intr) > -OVERLAP_PX:
            continue
        for T in (T0, T1):
            end = min(end, _gap(a, b, T, intr))
            if end <= best_gap:
                break
        else:
            best, best_gap = (a, b), end
    if best is None or best_gap < END_GAP_PX:
        raise SceneError("<occlusion>", "targets", "no pair apart at both ends, overlapping "
                         "mid-path")
    return scene_draw(q0, T_wc, _well_posed(list(best), 1, rng, centroid, OCCLUSION_SPREAD_M,
                                            T0, T_cd, intr), T_cd)


def _draw_rotation(kind: str, rng: np.random.Generator, kin: Kinematics,
                   intr: Intrinsics) -> dict:
    """A draw of the rotation family of ``kind`` (see the module docstring).

    Raises:
        SceneError: no room for another sphere near the centroid."""
    from scipy.spatial.transform import Rotation

    q0, T_wc = initial_configuration(rng, kin)
    z = rng.uniform(0.4, 0.55)
    centroid = np.array([0.0, 0.0, z])
    n = 3 if kind == "spheres" else int(rng.integers(2, 4))
    # inside a disc of 0.3 half-heights about the image centre: any roll keeps them in view
    reach = 0.3 * intr.height / 2 / intr.fy * z
    targets: list[dict] = []
    for _ in range(n):
        if kind == "spheres":
            targets.append(_near_centre(rng, centroid, targets,
                                        np.array([reach, reach, 0.05])))
        else:
            c = centroid + rng.uniform(-1, 1, 3) * [reach, reach, 0.04]
            nrm = Rotation.from_rotvec(rng.normal(size=3) * 0.3).apply([0, 0, -1.0])
            targets.append({"kind": "circle", "center": c, "normal": nrm,
                            "radius": rng.uniform(0.035, 0.055)})
    angle = rng.choice([-1.0, 1.0]) * np.deg2rad(rng.uniform(90.0, 170.0))
    t = rng.normal(size=3)
    t *= rng.uniform(0.0, 0.08) / np.linalg.norm(t)
    R = Rotation.from_rotvec([0.0, 0.0, angle]).as_matrix()
    return scene_draw(q0, T_wc, targets, make_transform(R, t))


def check_family(family: str, kind: str) -> None:
    """Raises InvalidArgumentError unless ``family`` builds ``kind`` scenes."""
    if family not in FAMILIES:
        raise InvalidArgumentError(f"family must be one of {', '.join(FAMILIES)}, got "
                                   f"{family!r}")
    if kind not in KINDS[family]:
        raise InvalidArgumentError(f"the {family} family builds {' or '.join(KINDS[family])} "
                                   f"scenes, not {kind!r}")


def family_scene(family: str, kind: str, seed: int, out_dir: Path,
                 resolution: tuple[int, int] = (320, 240), time_limit: float = 30.0,
                 attempts: int = 200, render_check: bool = True,
                 robot: RobotDescription = DEFAULT_ROBOT) -> Path:
    """Write a scene of ``family`` (see the module docstring) for ``robot`` as
    ``<family>_<kind>_<seed>.toml`` (``<kind>_<seed>.toml`` for easy) into ``out_dir``.

    Raises:
        InvalidArgumentError: an unknown family, or a kind the family does not build.
        SceneError: no valid scene in ``attempts`` draws.
    """
    check_family(family, kind)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if family == "easy":
        return random_scene(kind, seed, out_dir, resolution, time_limit=time_limit,
                            attempts=attempts, render_check=render_check, robot=robot)
    rng = np.random.default_rng([seed, FAMILIES.index(family), KINDS["easy"].index(kind)])
    kin = default_kinematics(robot)
    intr = generated_intrinsics(resolution)
    draws = {"fov": lambda: _draw_fov(rng, kin, intr),
             "occlusion": lambda: _draw_occlusion(rng, kin, intr),
             "rotation": lambda: _draw_rotation(kind, rng, kin, intr)}
    return write_valid_scene(
        scene_name(family, kind, seed), kind, seed, out_dir, resolution, time_limit, attempts,
        draws[family], render_check=render_check, check=family_check(family, robot),
        robot=robot,
        description=lambda d: f"{family} family, {kind}, seed {seed} (vs_mujoco.studies.families).")
