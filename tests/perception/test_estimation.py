"""Virtual visual servoing: recovery of known displacements, ambiguity, failures."""

import dataclasses

import numpy as np
import pytest
import scipy.linalg
import scipy.stats
from brute_force import central_difference, fit_conic, project
from scipy.spatial.transform import Rotation

from vs_mujoco.exceptions import EstimationError, TargetNotVisibleError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.features import add_uniform_noise
from vs_mujoco.geometry.frames import invert_transform, make_transform, pose_error
from vs_mujoco.geometry.primitives import Circle, Sphere
from vs_mujoco.geometry.targets import project_targets, stacked_features, targets_in_frame
from vs_mujoco.perception.estimation import (
    STOP_SINGULAR,
    estimate_displacement,
    pose_uncertainty,
    servo,
)
from vs_mujoco.pipeline.estimate import estimate_scene, measure
from vs_mujoco.scene.settings import EstimationConfig, default_layout
from vs_mujoco.sim.views import resolve_views

INTR = Intrinsics(450.0, 455.0, 401.0, 299.0, 800, 600)


def _random_displacement(model, rng, max_angle, max_t):
    """A displacement (camera pose in F0) with every target in front and inside the image."""
    lay = default_layout(model)
    while True:
        rv = rng.normal(size=3)
        rv *= rng.uniform(0, max_angle) / np.linalg.norm(rv)
        t = rng.uniform(-1, 1, 3) * max_t
        T = make_transform(Rotation.from_rotvec(rv).as_matrix(), t)
        try:
            projs = project_targets(model, T)
        except Exception:
            continue
        s, _ = stacked_features(projs, lay)
        px = lay.to_pixels(s, INTR)
        xs = px[[i for i, ty in enumerate(lay.types) if ty == "x"]]
        ys = px[[i for i, ty in enumerate(lay.types) if ty == "y"]]
        if xs.min() > 20 and xs.max() < 780 and ys.min() > 20 and ys.max() < 580:
            return T, s


@pytest.mark.parametrize("which", ["circles", "spheres"])
def test_exact_recovery_from_analytic_features(which, circles_scene, spheres_scene):
    scene = circles_scene if which == "circles" else spheres_scene
    views = resolve_views(scene)
    model = targets_in_frame(scene.targets, views.T_world_initial)
    lay = default_layout(model)
    rng = np.random.default_rng(3)
    cfg = dataclasses.replace(scene.estimation, restarts=0)
    for _ in range(10):
        T_true, s = _random_displacement(model, rng, np.deg2rad(40), 0.15)
        est = estimate_displacement(model, s, lay, INTR, cfg)
        dt, dr = pose_error(est.T, T_true)
        assert est.best.converged
        assert dt < 1e-7 and dr < 1e-7, (dt, dr)


def test_vvs_features_match_brute_force_at_the_end(circles_scene):
    """The pose found reproduces the desired image of sampled 3-D circle points."""
    views = resolve_views(circles_scene)
    model = targets_in_frame(circles_scene.targets, views.T_world_initial)
    lay = default_layout(model)
    T_true = views.T_initial_desired
    s, _ = stacked_features(project_targets(model, T_true), lay)
    est = estimate_displacement(model, s, lay, INTR, dataclasses.replace(
        circles_scene.estimation, restarts=0))
    from brute_force import circle_points

    T_cw = invert_transform(est.T)
    for g in model:
        P = circle_points(g.center, g.normal, g.radius, 400) @ T_cw[:3, :3].T + T_cw[:3, 3]
        k_ref = fit_conic(project(P))
        T_cw_true = invert_transform(T_true)
        P2 = circle_points(g.center, g.normal, g.radius, 400) @ T_cw_true[:3, :3].T \
            + T_cw_true[:3, 3]
        k_true = fit_conic(project(P2))
        k_ref, k_true = k_ref / np.linalg.norm(k_ref), k_true / np.linalg.norm(k_true)
        assert min(np.abs(k_ref - k_true).max(), np.abs(k_ref + k_true).max()) < 1e-8


@pytest.mark.parametrize("which", ["circles", "spheres"])
def test_rendered_noiseless_true_K_within_1mm_01deg(which, circles_sim, spheres_sim):
    sim, scene = circles_sim if which == "circles" else spheres_sim
    views = resolve_views(scene)
    rep = estimate_scene(scene, sim, views, noise_px=0.0, intrinsics="true")
    dt, dr = rep.error
    assert rep.estimate.best.converged
    assert dt < 1e-3 and np.rad2deg(dr) < 0.1, (dt, np.rad2deg(dr))


def test_ambiguity_of_two_coplanar_circles_is_reported():
    """Two coplanar circles look the same after a half turn about the line through their
    centres: both poses must be reported."""
    a = np.deg2rad(35)
    n = np.array([0.0, np.sin(a), -np.cos(a)])
    c1, c2 = np.array([-0.07, 0.0, 0.6]), np.array([0.07, 0.0, 0.6])
    model = (Circle("a", c1, n, 0.05, (1.0, 0.0, 0.0), 0.01),
             Circle("b", c2, n, 0.03, (0.0, 1.0, 0.0), 0.01))
    lay = default_layout(model)
    T_true = make_transform(Rotation.from_rotvec([0.2, -0.15, 0.1]).as_matrix(),
                            [0.03, 0.05, 0.04])
    s, _ = stacked_features(project_targets(model, T_true), lay)
    # the mirror pose, built from geometry: half turn about the line through c1, c2
    u = (c2 - c1) / np.linalg.norm(c2 - c1)
    Rm = Rotation.from_rotvec(np.pi * u).as_matrix()
    T_mirror = make_transform(Rm, c1 - Rm @ c1) @ T_true
    s_m, _ = stacked_features(project_targets(model, T_mirror), lay)
    assert np.abs(lay.pixel_error(s_m, s, INTR)).max() < 1e-9  # same view: a true ambiguity
    cfg = EstimationConfig(restarts=16)
    est = estimate_displacement(model, s, lay, INTR, cfg, np.random.default_rng(0))
    assert est.ambiguous
    found = [min(pose_error(c, T)[0] for c, _ in est.candidates) for T in (T_true, T_mirror)]
    assert max(found) < 1e-6, found


def test_unique_scene_is_not_ambiguous(spheres_scene):
    views = resolve_views(spheres_scene)
    model = targets_in_frame(spheres_scene.targets, views.T_world_initial)
    lay = default_layout(model)
    s, _ = stacked_features(project_targets(model, views.T_initial_desired), lay)
    est = estimate_displacement(model, s, lay, INTR, spheres_scene.estimation)
    assert not est.ambiguous and len(est.candidates) == 1


def test_single_sphere_is_singular():
    model = (Sphere("s", np.array([0.0, 0.0, 0.5]), 0.05, (1.0, 0.0, 0.0)),)
    lay = default_layout(model)
    s, _ = stacked_features(project_targets(model, make_transform(np.eye(3), [0.02, 0, 0])), lay)
    run = servo(model, s, lay, INTR, EstimationConfig())
    assert run.stop == STOP_SINGULAR and not run.converged
    with pytest.raises(EstimationError, match="rank < 6"):
        estimate_displacement(model, s, lay, INTR, EstimationConfig())


def test_bad_features_are_rejected(spheres_scene):
    model = spheres_scene.targets
    lay = default_layout(model)
    with pytest.raises(EstimationError, match="9 finite numbers"):
        estimate_displacement(model, np.zeros(5), lay, INTR, EstimationConfig())
    with pytest.raises(EstimationError, match="finite"):
        estimate_displacement(model, np.full(9, np.nan), lay, INTR, EstimationConfig())


def test_unreachable_features_end_with_an_error(spheres_scene):
    """Desired features no camera pose can give (a sphere image of impossible size relative
    to the others) must not return a pose."""
    views = resolve_views(spheres_scene)
    model = targets_in_frame(spheres_scene.targets, views.T_world_initial)
    lay = default_layout(model)
    s, _ = stacked_features(project_targets(model, views.T_initial_desired), lay)
    s = s.copy()
    s[2] /= 50.0  # 'far' sphere 7x larger, while the others keep their size and place
    with pytest.raises(EstimationError, match="did not converge"):
        estimate_displacement(model, s, lay, INTR, EstimationConfig(restarts=2,
                                                                      max_iterations=200))


def test_target_missing_in_view_raises(circles_sim):
    sim, scene = circles_sim
    views = resolve_views(scene)
    q = views.q_initial.copy()
    q[0] += 0.8  # turn the arm away: the targets leave the image
    sim.set_q(q)
    try:
        with pytest.raises(TargetNotVisibleError):
            measure(sim, scene, default_layout(scene.targets), np.random.default_rng(0), 0.0)
    finally:
        sim.set_q(views.q_initial)


@pytest.mark.parametrize("sphere", ["inv_m00", "moments"])
def test_pixel_length_jacobian_matches_finite_differences(spheres_scene, sphere):
    from vs_mujoco.geometry.features import FeatureLayout, feature_kind

    names = [t.name for t in spheres_scene.targets]
    lay = FeatureLayout.build(names, [feature_kind("sphere", sphere)] * len(names))
    views = resolve_views(spheres_scene)
    s, _ = stacked_features(project_targets(spheres_scene.targets, views.T_world_initial), lay)
    g = lay.pixel_length_jacobian(s, INTR)
    J = central_difference(lambda x: lay.pixel_lengths(lay.to_pixels(x, INTR)), s,
                           1e-7 * np.maximum(np.abs(s), 1e-3))
    np.testing.assert_allclose(g, J, rtol=1e-5, atol=1e-9 * np.abs(J).max())
    # each of these pixel lengths depends on its own feature only
    assert np.abs(g - np.diag(np.diag(g))).max() == 0.0


def test_moment_pixel_lengths_jacobian_and_inverse():
    """Table 1's circle moments: mu11's pixel length depends on mu20 and mu02 of its target
    (finite differences), it is smooth through mu11 = 0, and from_pixel_lengths inverts it."""
    from vs_mujoco.geometry.features import FeatureLayout

    lay = FeatureLayout.build(["a", "b"], ["moments", "moments"])
    rng = np.random.default_rng(3)
    for mu11 in (0.0, 1e-4, -3e-3):
        s = np.array([0.1, -0.05, 0.01, mu11, 0.006, -0.2, 0.1, 0.004, -mu11, 0.009])
        s += rng.normal(0, 1e-5, s.shape) * (np.arange(10) % 5 < 2)
        J = central_difference(lambda x: lay.pixel_lengths(lay.to_pixels(x, INTR)), s,
                               1e-7 * np.maximum(np.abs(s), 1e-3))
        np.testing.assert_allclose(lay.pixel_length_jacobian(s, INTR), J, rtol=1e-6,
                                   atol=1e-6 * np.abs(J).max())
        ell = lay.pixel_lengths(lay.to_pixels(s, INTR))
        np.testing.assert_allclose(lay.to_normalised(lay.from_pixel_lengths(ell), INTR), s,
                                   rtol=1e-12, atol=1e-15)
    # mu11's row couples to its own target's mu20 and mu02 only
    Jm = lay.pixel_length_jacobian(s, INTR)
    assert set(np.flatnonzero(Jm[3])) == {2, 3, 4} and set(np.flatnonzero(Jm[8])) == {7, 8, 9}


def test_a_converged_wrong_minimum_from_f0_is_not_the_estimate(tmp_path):
    """A random three-sphere scene (spheres, seed 1019) where VVS from F0 (the paper's start)
    stops at a stationary point 1 px from the image, 0.6 m from the truth: with noiseless
    features the estimate is the start that explains the image exactly."""
    from vs_mujoco.geometry.frames import pose_error
    from vs_mujoco.geometry.targets import project_targets, stacked_features, targets_in_frame
    from vs_mujoco.perception.estimation import TIE_PX, estimate_displacement
    from vs_mujoco.scene.loader import load_scene
    from vs_mujoco.scene.settings import default_layout
    from vs_mujoco.sim.robot import Kinematics
    from vs_mujoco.sim.views import resolve_views
    from vs_mujoco.studies.random_scenes import random_scene

    scene = load_scene(random_scene("spheres", 1019, tmp_path, render_check=False))
    v = resolve_views(scene, Kinematics(scene.camera.T_hand_camera))
    model = targets_in_frame(scene.targets, v.T_world_initial)
    layout = default_layout(model)
    s, _ = stacked_features(project_targets(model, v.T_initial_desired), layout)
    est = estimate_displacement(model, s, layout, scene.camera.intrinsics, scene.estimation)
    first = est.runs[0]
    assert first.converged and first.residual_px > 0.5
    assert pose_error(first.T, v.T_initial_desired)[0] > 0.1
    assert est.best.residual_px < first.residual_px - TIE_PX
    dt, dr = pose_error(est.T, v.T_initial_desired)
    assert dt < 1e-4 and dr < 1e-4


def test_the_roll_aligned_start_is_the_true_pose_of_a_pure_roll(circles_scene, spheres_scene):
    """F0 rolled about its optical axis by 60-170 degrees (either way): the image turns
    rigidly, and the start built from the targets' image centroids is that pose."""
    from vs_mujoco.perception.starts import roll_aligned_start

    for scene in (circles_scene, spheres_scene):
        views = resolve_views(scene)
        model = targets_in_frame(scene.targets, views.T_world_initial)
        lay = default_layout(model)
        for deg in (60.0, -100.0, 170.0):
            T = make_transform(Rotation.from_euler("z", deg, degrees=True).as_matrix(),
                               np.zeros(3))
            s, _ = stacked_features(project_targets(model, T), lay)
            start = roll_aligned_start(model, s, lay)
            dt, dr = pose_error(start, T)
            assert dt < 1e-12 and dr < 1e-9, (deg, dr)
    one = targets_in_frame(spheres_scene.targets[:1], views.T_world_initial)
    assert roll_aligned_start(one, np.zeros(3), default_layout(one)) is None


def test_an_ambiguous_estimate_goes_to_the_pose_the_arm_can_take():
    """tests/data/two_rings_roll.toml (two rings, a 109-degree roll; rotation_circles_08217
    as first built). Without the roll-aligned start no start found the true pose; with it,
    the true pose is a candidate, but noise makes a wrong one 36 cm away fit better. Given the
    arm, the estimate takes the candidate it can reach: within 3 cm and 5 degrees of the
    truth."""
    from pathlib import Path

    from vs_mujoco.scene.loader import load_scene
    from vs_mujoco.sim.robot import Kinematics
    from vs_mujoco.sim.simulation import Simulation

    scene = load_scene(Path(__file__).parents[1] / "data" / "two_rings_roll.toml")
    kin = Kinematics(scene.camera.T_hand_camera)
    views = resolve_views(scene, kin)
    with Simulation(scene) as sim:
        blind = estimate_scene(scene, sim, views)
        aware = estimate_scene(scene, sim, views, arm=(kin, views))
    assert blind.estimate.ambiguous and blind.choice == ""
    assert blind.error[0] > 0.3  # the best fit is the wrong pose
    assert any(pose_error(T, views.T_initial_desired)[0] < 0.03
               for T, _ in blind.estimate.candidates)
    dt, dr = aware.error
    assert dt < 0.03 and dr < np.deg2rad(5.0), (dt, dr)
    assert aware.choice.startswith("candidate 1")
    assert aware.to_dict()["choice"] == aware.choice


def test_the_estimate_command_says_which_candidate_it_took(tmp_path, capsys):
    """`vs-mujoco estimate` on the two-ring roll scene prints why the returned candidate is
    not the best-fitting one, and writes it into estimate.json."""
    import json
    from pathlib import Path

    from vs_mujoco.cli.main import main

    scene = Path(__file__).parents[1] / "data" / "two_rings_roll.toml"
    assert main(["estimate", str(scene), "--out", str(tmp_path / "e")]) == 0
    out = capsys.readouterr().out
    assert "estimate: candidate 1 (0.48 px) chosen" in out
    rec = json.loads((tmp_path / "e" / "estimate.json").read_text())
    assert rec["choice"].startswith("candidate 1")


MC_DRAWS = 2000


def _se3_log(D):
    """[v, omega] (6,) with ``D = se3_exp([v, omega])``: scipy's matrix logarithm (independent
    of the package's exponential)."""
    X = scipy.linalg.logm(D).real
    return np.array([X[0, 3], X[1, 3], X[2, 3], X[2, 1], X[0, 2], X[1, 0]])


def _wishart_eigenvalue_bounds(n, p=6, alpha=1e-3):
    """The alpha quantile of the smallest and the 1 - alpha quantile of the largest eigenvalue
    of a sample covariance of n Gaussian draws of identity covariance (Wishart(n - 1, I_p) /
    (n - 1)), by 20000 simulated matrices."""
    W = scipy.stats.wishart.rvs(n - 1, np.eye(p), size=20000,
                                random_state=np.random.default_rng(0)) / (n - 1)
    ev = np.linalg.eigvalsh(W)
    return float(np.quantile(ev[:, 0], alpha)), float(np.quantile(ev[:, -1], 1 - alpha))


def _outside(ev, lo, hi):
    return ev[0] < lo or ev[-1] > hi


@pytest.mark.timeout(900)  # 2000 fits: about 10 s on an idle core, minutes on a loaded one
@pytest.mark.parametrize("which", ["circles", "spheres"])
def test_pose_uncertainty_matches_monte_carlo_vvs(which, circles_scene, spheres_scene):
    """The linearised covariance against the spread of 2000 VVS fits, each of the uniform
    feature noise (+-0.5 px on every pixel length, averaged over 2 images) and run from the true
    pose to the least-squares optimum (unit-gain Gauss-Newton to the stationary point, as
    ``refine`` ends). The fits' twists are read in the covariance's own chart, the se(3)
    logarithm of ``T^-1 T_hat`` (the camera-centre offset ``t = V(omega) v`` differs from v at
    second order, which the thin directions of this covariance resolve).

    Statistics: whitened by a correct covariance, the sample covariance of n draws is
    Wishart(n - 1, I_6) / (n - 1) for Gaussian twists; its smallest and largest eigenvalues must
    lie within that law's 0.1 % and 99.9 % quantiles (simulated; 0.852 and 1.168 for n = 2000),
    a false alarm of at most 0.2 %. The twists are sums of 24 uniform variables, lighter-tailed
    than Gaussian, so the sample covariance spreads less and the bounds are conservative. The
    first-order model's neglected second-order terms, measured on the same draws by
    ``scripts/pose_uncertainty_check.py``, add 0.5 % along the worst axis at this noise.
    The reported sigmas are checked the same way along their directions (chi-square). Power:
    the same draws must reject a covariance 1.3x too small or too large along any
    whitened axis (for n = 2000 a 1.3x spike exceeds the upper bound with probability
    0.9999)."""
    scene = circles_scene if which == "circles" else spheres_scene
    views = resolve_views(scene)
    model = targets_in_frame(scene.targets, views.T_world_initial)
    lay = default_layout(model)
    T = views.T_initial_desired
    s_true, _ = stacked_features(project_targets(model, T), lay)
    a, frames = 0.5, 2
    u = pose_uncertainty(model, T, lay, INTR, a, frames)
    rng = np.random.default_rng(5)
    # within the threshold from the start: unit-gain Gauss-Newton steps to the stationary point
    cfg = dataclasses.replace(scene.estimation, restarts=0, threshold_px=1e3)
    twists = []
    for _ in range(MC_DRAWS):
        s = np.mean([add_uniform_noise(s_true, lay, INTR, a, rng) for _ in range(frames)], axis=0)
        run = servo(model, s, lay, INTR, cfg, T)
        assert run.stop == "stationary"
        twists.append(_se3_log(invert_transform(T) @ run.T))
    C = np.cov(np.array(twists).T)
    lo, hi = _wishart_eigenvalue_bounds(MC_DRAWS)
    W = np.linalg.inv(np.linalg.cholesky(u.covariance))
    ev = np.linalg.eigvalsh(W @ C @ W.T)
    assert not _outside(ev, lo, hi), (ev, lo, hi)
    # the reported sigmas: the fits' variance along the model's worst translation (rotation)
    # direction d is sigma^2 chi2(n - 1) / (n - 1); within its 0.1 % and 99.9 % quantiles
    q = scipy.stats.chi2.ppf([1e-3, 1 - 1e-3], MC_DRAWS - 1) / (MC_DRAWS - 1)
    for block, sigma in ((slice(0, 3), u.sigma_t_m), (slice(3, 6), u.sigma_r_rad)):
        d = np.linalg.eigh(u.covariance[block, block])[1][:, -1]
        assert q[0] < d @ C[block, block] @ d / sigma**2 < q[1], (block, sigma)
    for k in range(6):
        for f in (1.3, 1 / 1.3):
            Wf = np.diag(np.where(np.arange(6) == k, np.sqrt(f), 1.0)) @ W
            assert _outside(np.linalg.eigvalsh(Wf @ C @ Wf.T), lo, hi), (k, f)


def test_pose_uncertainty_of_a_single_sphere_is_an_error(spheres_scene):
    views = resolve_views(spheres_scene)
    model = targets_in_frame(spheres_scene.targets, views.T_world_initial)[:1]
    with pytest.raises(EstimationError, match="do not fix the pose"):
        pose_uncertainty(model, np.eye(4), default_layout(model), INTR, 0.5)
