"""Camera displacement from two views by virtual visual servoing (the paper's Section 3).

A virtual camera starts at the initial camera frame F0 = {I, 0}, in which the target model is
known (approximately). It is driven by the IBVS law of eq. (12),
``T = -lambda L^+ (s(T_k) - s*)``, and moves by the exponential map of that twist each
iteration: ``T_{k+1} = T_k exp(T)``, until the features it would see match the features
``s*`` measured in the desired image. Its final pose is the displacement {R, t} from F0 to
the desired camera frame F*.

All poses are of the virtual camera in F0 (OpenCV camera axes); features are in normalised
image coordinates of the *estimated* intrinsics; errors are in px of those intrinsics (each
feature's pixel length, see :meth:`FeatureLayout.pixel_lengths`).

Interaction matrix ``L^`` (``EstimationConfig.interaction``):

* ``"current"`` (default): L at the virtual camera's pose, exact for the model. Gauss-Newton
  on the reprojection error, which is what VVS is; it converges the farthest.
* ``"desired"``: L from the measured desired ellipses, with the depth/plane parameters of the
  current virtual pose (the desired depths are unknown before the estimate exists).
* ``"mean"``: the mean of the two (Malis' choice for IBVS).

Weighting: eq. (12)'s ``L^+ (s - s*)`` is a least-squares solve, and the paper's features mix
scales (1/m00 is ~100 in normalised units where the centroids are ~0.1), so unweighted it
fits the areas and all but ignores the centroids (and stalls in local minima far from the
pose). Each row is therefore expressed in px first (the pixel-length gradient of
:meth:`FeatureLayout.pixel_length_jacobian` times L, and the pixel errors): a least-squares
fit of the image in pixels.

The paper stops at a 1 px largest error. With ``refine`` (default) the iteration goes on, with
unit gain once within the threshold, to the least-squares optimum (a stationary point): with
noiseless features this recovers the pose far more precisely than a 1 px stop.

Ambiguity: more than one camera frame can give the same view (two coplanar circles are seen
identically after a half turn about the line through their centres, for example). Besides the
start at F0 and F0 rolled about its optical axis by the turn of the image centroids
(:func:`vs_mujoco.perception.starts.roll_aligned_start`: large rolls lie outside F0's basin),
``restarts`` starts are drawn by rotating F0 rigidly about the targets' centroid (which keeps
the targets in front of the camera), and the converged poses are clustered; more than one
cluster is reported as ambiguous, with every candidate. The best estimate is the converged
start with the smallest residual, or the first of the two informed starts (F0, then the rolled
one) within ``TIE_PX`` of that.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vs_mujoco.exceptions import ControlError, EstimationError, ProjectionError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.features import FeatureLayout
from vs_mujoco.geometry.frames import pose_error, se3_exp
from vs_mujoco.geometry.least_squares import pixel_weighted_solve
from vs_mujoco.geometry.primitives import Target
from vs_mujoco.geometry.projection import Projection
from vs_mujoco.geometry.targets import (
    choose_interaction,
    interaction_with_planes,
    project_targets,
    stacked_features,
)
from vs_mujoco.perception.starts import random_starts, roll_aligned_start
from vs_mujoco.scene.settings import EstimationConfig

__all__ = ["MAX_CONDITION", "SAME_POSE_M", "SAME_POSE_RAD", "STOP_DIVERGED",
           "STOP_MAX_ITERATIONS", "STOP_SINGULAR", "TIE_PX", "STOP_STATIONARY", "STOP_THRESHOLD",
           "Estimate", "PoseUncertainty", "VvsRun", "estimate_displacement", "pose_uncertainty",
           "servo"]

STOP_THRESHOLD = "threshold"
STOP_STATIONARY = "stationary"
STOP_MAX_ITERATIONS = "max_iterations"
STOP_DIVERGED = "diverged"
STOP_SINGULAR = "singular"

#: Two converged poses closer than this are the same candidate (m, rad).
SAME_POSE_M = 5e-3
#: The start at F0 (the paper's), then the roll-aligned one, is kept as the best unless another
#: converged start explains the image better by more than this [px] (a tie, e.g. a symmetric
#: view, goes to F0's: the smaller displacement).
TIE_PX = 0.1
SAME_POSE_RAD = np.deg2rad(1.0)
#: cond(L) above this is a singular interaction matrix (the features do not fix the pose).
MAX_CONDITION = 1e8


@dataclass
class VvsRun:
    """One virtual-servoing run from one start.

    Attributes:
        start: pose (4, 4) the virtual camera started from, in F0.
        poses: (N, 4, 4) virtual camera poses, per iteration, in F0 (N = iterations + 1).
        features: (N, F) the virtual features (normalised, estimated K).
        errors_px: (N, F) signed feature errors against the desired features [px].
        stop: why it stopped (one of the ``STOP_*`` strings).
        converged: stopped at the threshold or a stationary point with a residual under
            ``accept_px``.
        message: what went wrong, when something did.
    """

    start: np.ndarray
    poses: np.ndarray
    features: np.ndarray
    errors_px: np.ndarray
    stop: str
    converged: bool
    message: str = ""

    @property
    def T(self) -> np.ndarray:
        """Final pose (4, 4): the estimated displacement {R, t}."""
        return self.poses[-1]

    @property
    def iterations(self) -> int:
        """Iterations run."""
        return len(self.poses) - 1

    @property
    def residual_px(self) -> float:
        """Largest absolute feature error at the end [px]."""
        return float(np.max(np.abs(self.errors_px[-1])))


@dataclass
class Estimate:
    """The displacement estimate and its alternatives.

    Attributes:
        best: the run whose pose is returned: the converged run with the smallest residual,
            or the start at F0 (else the roll-aligned start) when it converged within
            ``TIE_PX`` of that.
        runs: every run (the F0 start first, then the roll-aligned one where there is one).
        candidates: distinct converged poses (4, 4) with their residuals [px], best first: those
            whose residual is within ``threshold_px`` of the best one's.
    """

    best: VvsRun
    runs: list[VvsRun]
    candidates: list[tuple[np.ndarray, float]] = field(default_factory=list)

    @property
    def T(self) -> np.ndarray:
        """Estimated displacement (4, 4): the desired camera frame in the initial one."""
        return self.best.T

    @property
    def ambiguous(self) -> bool:
        """More than one distinct camera pose explains the desired features."""
        return len(self.candidates) > 1

    def choose(self, k: int) -> Estimate:
        """The same estimate with candidate ``k`` (an index into :attr:`candidates`) as the
        best, first among the candidates."""
        T = self.candidates[k][0]
        run = next(r for r in self.runs if r.converged and np.array_equal(r.T, T))
        order = [k] + [i for i in range(len(self.candidates)) if i != k]
        return Estimate(run, self.runs, [self.candidates[i] for i in order])


def _const(a: np.ndarray) -> Callable[[], np.ndarray]:
    return lambda: a


def _desired_L_of(projs: list[Projection], s_des: np.ndarray,
                  layout: FeatureLayout) -> Callable[[], np.ndarray]:
    return lambda: _desired_L(projs, s_des, layout)


def _desired_L(projs: list[Projection], s_des: np.ndarray, layout: FeatureLayout) -> np.ndarray:
    """L of the desired ellipses, with each target's plane from the current projection."""
    ells = []
    for i, (p, k) in enumerate(zip(projs, layout.kinds, strict=True)):
        sd = s_des[layout.target_index == i]
        e = p.ellipse
        # the desired ellipse: centroid and extremes (circle) or area (sphere) from s*
        if k == "circle":
            xc, yc, xmax, ymax = sd[:4]
            e_des = type(e)(xc, yc, (xmax - xc) ** 2, e.mu11, (ymax - yc) ** 2, e.units)
        elif k == "sphere":
            scale = 1.0 / (sd[2] * e.m00)  # area ratio, applied to the current shape
            e_des = type(e)(sd[0], sd[1], e.mu20 * scale, e.mu11 * scale, e.mu02 * scale,
                            e.units)
        else:
            e_des = e
        ells.append(e_des)
    return interaction_with_planes(ells, projs, layout)


def servo(model: tuple[Target, ...], s_desired: np.ndarray, layout: FeatureLayout,
          intr: Intrinsics, config: EstimationConfig,
          T_start: np.ndarray | None = None) -> VvsRun:
    """Run VVS from one start.

    Args:
        model: targets in F0.
        s_desired: (F,) desired features, normalised with ``intr``.
        layout: feature layout of ``model``.
        intr: the estimated intrinsics (for pixel errors and the threshold).
        config: gain, iterations, threshold, interaction variant.
        T_start: (4, 4) starting pose in F0 (default identity).
    """
    T = np.eye(4) if T_start is None else np.array(T_start, dtype=float)
    start = T.copy()
    poses, feats, errs = [], [], []
    stop, message = STOP_MAX_ITERATIONS, ""
    within = False
    for it in range(config.max_iterations + 1):
        try:
            projs = project_targets(model, T)
        except ProjectionError as e:
            stop, message = STOP_DIVERGED, f"iteration {it}: {e}"
            break
        s, L_cur = stacked_features(projs, layout)
        err = layout.pixel_error(s, s_desired, intr)
        if not np.all(np.isfinite(err)):
            stop, message = STOP_DIVERGED, f"iteration {it}: non-finite features"
            break
        poses.append(T.copy())
        feats.append(s)
        errs.append(err)
        emax = float(np.max(np.abs(err)))
        if emax < config.threshold_px:
            within = True
            if not config.refine:
                stop = STOP_THRESHOLD
                break
        if it == config.max_iterations:
            break
        L = choose_interaction(config.interaction, _const(L_cur),
                               _desired_L_of(projs, s_desired, layout))
        try:
            step, _, Lpx = pixel_weighted_solve(L, s, s_desired, layout, intr)
        except ControlError as e:
            stop, message = STOP_DIVERGED, f"iteration {it}: {e}"
            break
        sv = np.linalg.svd(Lpx, compute_uv=False)
        if len(sv) < 6 or sv[5] <= sv[0] / MAX_CONDITION:
            stop = STOP_SINGULAR
            message = (f"iteration {it}: interaction matrix of rank < 6 (singular values "
                       f"{np.array2string(sv, precision=3)}); the features do not fix the pose")
            break
        gain = 1.0 if within else config.gain
        # eq. (12) with every row in px (pixel lengths): see the module docstring
        twist = -gain * step
        T = T @ se3_exp(twist)
        if np.linalg.norm(twist[:3]) < 1e-9 * gain and np.linalg.norm(twist[3:]) < 1e-9 * gain:
            stop = STOP_STATIONARY  # (with refine, or a local minimum above the threshold)
            break
    if not poses:
        raise EstimationError(f"virtual visual servoing could not start: {message}")
    errs_a = np.array(errs)
    final = float(np.max(np.abs(errs_a[-1])))
    if stop == STOP_MAX_ITERATIONS and within:
        stop = STOP_THRESHOLD  # met the threshold; refinement ran out of iterations
    converged = stop in (STOP_THRESHOLD, STOP_STATIONARY) and final <= max(
        config.accept_px, config.threshold_px)
    if stop == STOP_STATIONARY and not converged:
        message = f"stationary at a {final:.2f} px residual: a local minimum"
    return VvsRun(start, np.array(poses), np.array(feats), errs_a, stop, converged, message)


def estimate_displacement(model: tuple[Target, ...], s_desired: np.ndarray,
                          layout: FeatureLayout, intr: Intrinsics, config: EstimationConfig,
                          rng: np.random.Generator | None = None) -> Estimate:
    """The displacement {R, t} from the initial camera frame F0 to the desired one.

    Args:
        model: the targets in F0 (approximately known).
        s_desired: (F,) features measured in the desired image, normalised with ``intr``.
        layout: the feature layout of ``model`` (eq. 13 for circles, eq. 18 for spheres).
        intr: the estimated intrinsics.
        config: gain, threshold, iterations, interaction variant, restarts.
        rng: for the extra starts (default: seeded 0, deterministic).

    Returns:
        The estimate, its runs and the distinct candidate poses.

    Raises:
        EstimationError: no start converged (the message gives each start's outcome), or the
            interaction matrix is singular at the start.
    """
    s_desired = np.asarray(s_desired, dtype=float)
    if s_desired.shape != (layout.size,) or not np.all(np.isfinite(s_desired)):
        raise EstimationError(f"desired features must be {layout.size} finite numbers "
                              f"({', '.join(layout.names)}); got shape {s_desired.shape}")
    rng = rng if rng is not None else np.random.default_rng(0)
    first = servo(model, s_desired, layout, intr, config)
    if first.stop == STOP_SINGULAR and first.iterations == 0:
        raise EstimationError(f"virtual visual servoing: {first.message}")
    aligned = roll_aligned_start(model, s_desired, layout)
    informed = [first] + ([] if aligned is None else
                          [servo(model, s_desired, layout, intr, config, aligned)])
    runs = informed + [servo(model, s_desired, layout, intr, config, T0)
                       for T0 in random_starts(model, config.restarts, rng)]
    ok = [r for r in runs if r.converged]
    if not ok:
        detail = "; ".join(f"start {i}: {r.stop} after {r.iterations} iterations, residual "
                           f"{r.residual_px:.2f} px {r.message}".strip()
                           for i, r in enumerate(runs))
        raise EstimationError(f"virtual visual servoing did not converge from any of "
                              f"{len(runs)} starts ({detail})")
    # the best explains the image best (a wrong local minimum can also converge below the
    # threshold, with a larger residual than the true pose's)
    best = min(ok, key=lambda r: r.residual_px)
    tied = [r for r in informed if r.converged and r.residual_px <= best.residual_px + TIE_PX]
    if tied:
        best = tied[0]
    candidates: list[tuple[np.ndarray, float]] = []
    # a candidate explains the image about as well as the best one (within the threshold)
    limit = best.residual_px + config.threshold_px
    for r in sorted(ok, key=lambda r: (r is not best, r.residual_px)):
        if r.residual_px <= limit and all(not _same_pose(r.T, c) for c, _ in candidates):
            candidates.append((r.T, r.residual_px))
    return Estimate(best, runs, candidates)


@dataclass(frozen=True)
class PoseUncertainty:
    """The linearised uncertainty of a pose estimated from an image (:func:`pose_uncertainty`).

    Attributes:
        covariance: (6, 6) covariance of the twist [v (m), omega (rad)] that moves the camera
            from the true pose to the estimate, in the camera frame at the true pose (OpenCV
            axes): the estimate is ``T exp(twist)``, the twist the se(3) logarithm of ``T^-1
            T_hat`` (its v is not the camera-centre offset ``V(omega) v``; they differ at
            second order).
        sigma_t_m: the standard deviation [m] of the camera centre along its worst direction
            (square root of the largest eigenvalue of the translation block).
        sigma_r_rad: the same for the rotation [rad].
    """

    covariance: np.ndarray
    sigma_t_m: float
    sigma_r_rad: float


def pose_uncertainty(model: tuple[Target, ...], T: np.ndarray, layout: FeatureLayout,
                     intr: Intrinsics, noise_px: float, frames: int = 1) -> PoseUncertainty:
    """How well an image fixes the camera pose that took it: the covariance of the
    least-squares pose fit (what VVS with ``refine`` converges to) to first order, when each
    feature's pixel length carries independent uniform noise of half-width ``noise_px``
    (variance ``noise_px^2 / 3``), averaged over ``frames`` images:
    ``cov = var (J^T J)^-1``, J (F, 6) the features' pixel-length Jacobian D L at ``T``.

    First order: the fit's twist is ``(J^T J)^-1 J^T eps`` plus terms of second order in the
    noise eps, which this neglects; their share grows with ``noise_px^2`` and depends on the
    scene (``scripts/pose_uncertainty_check.py`` measures it; see the estimation page).

    Args:
        model: the targets in F0; T: (4, 4) the camera pose in F0 the image is taken from.
        intr: the intrinsics that turn the features into px.

    Raises:
        ProjectionError: a target has no image from ``T``.
        EstimationError: the features do not fix the pose there (J of rank < 6).
    """
    s, L = stacked_features(project_targets(model, np.asarray(T, dtype=float)), layout)
    J = layout.pixel_length_jacobian(s, intr) @ L
    sv = np.linalg.svd(J, compute_uv=False)
    if len(sv) < 6 or sv[5] <= sv[0] / MAX_CONDITION:
        raise EstimationError(f"the features do not fix the pose (singular values "
                              f"{np.array2string(sv, precision=3)})")
    cov = noise_px**2 / 3.0 / max(int(frames), 1) * np.linalg.inv(J.T @ J)
    return PoseUncertainty(cov, float(np.sqrt(np.linalg.eigvalsh(cov[:3, :3])[-1])),
                           float(np.sqrt(np.linalg.eigvalsh(cov[3:, 3:])[-1])))


def _same_pose(A: np.ndarray, B: np.ndarray) -> bool:
    dt, da = pose_error(A, B)
    return dt < SAME_POSE_M and da < SAME_POSE_RAD
