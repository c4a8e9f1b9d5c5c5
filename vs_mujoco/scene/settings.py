"""A validated scene and its settings: camera, desired view, planner, controller, estimation.

Plain frozen records (SI units; the units of each field are on it). Every number field of the
planner, controller and estimation settings declares its admissible range in its metadata
(:func:`bounded`); :mod:`vs_mujoco.scene.loader` enforces them when it reads a scene file, and its
messages state the range.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.features import FeatureLayout, feature_kind
from vs_mujoco.geometry.frames import transform_from_rotvec
from vs_mujoco.geometry.primitives import Obstacle, Target
from vs_mujoco.scene.robots import DEFAULT_ROBOT, PANDA, RobotDescription

__all__ = ["DEFAULT_HAND_EYE_ROTVEC", "DEFAULT_HAND_EYE_TRANSLATION", "CameraConfig",
           "ControllerConfig", "DesiredConfig", "EstimationConfig", "FeatureConfig", "MAX_FRAMES",
           "MAX_SEGMENTS", "PHYSICS_RATE_HZ", "PlannerConfig", "Scene", "bounded"]

#: The Panda's default hand-eye pose (each robot's is on its description,
#: :mod:`vs_mujoco.scene.robots`): camera in ``panda_hand``, OpenCV axes.
DEFAULT_HAND_EYE_TRANSLATION = PANDA.hand_eye_translation
DEFAULT_HAND_EYE_ROTVEC = PANDA.hand_eye_rotvec
#: the physics rate of the simulation (``model.opt.timestep`` = 2 ms); a camera cannot be faster
PHYSICS_RATE_HZ = 500.0
#: most camera frames a run may take (time_limit x camera_rate_hz): beyond this a run is
#: rejected before it starts
MAX_FRAMES = 100_000
#: most segments a path may be cut into (``planner.segment_length`` against the path length)
MAX_SEGMENTS = 20_000


def bounded(default: Any, lo: float | None = None, hi: float | None = None, *,
            lo_open: bool = False, unit: str = "") -> Any:
    """A dataclass field with a default and an admissible range [lo, hi] (``lo_open``: (lo,
    hi]); ``unit`` is printed after the range in messages."""
    return field(default=default, metadata={"lo": lo, "hi": hi, "lo_open": lo_open,
                                            "unit": unit})


NO_DISTORTION = (0.0, 0.0, 0.0, 0.0, 0.0)
#: how the loop renders the extraction's search windows (``camera.render_window``): each
#: pixel the full frame's (the default); through a frustum narrowed to each window (single
#: edge pixels may differ: the statuses stay, the centroids within ``FRUSTUM_BOUND_PX``, the
#: second moments not bounded); the full frame every time (:mod:`vs_mujoco.sim.windowed`)
RENDER_WINDOWS = ("exact", "frustum", "full")


@dataclass(frozen=True)
class CameraConfig:
    """Camera of the scene, and its imperfections (each off by default).

    Attributes:
        intrinsics: the true K used to render.
        intrinsics_estimate: the K that estimation, planning and control believe.
        T_hand_camera: camera pose in the robot's flange frame (``panda_hand`` for the
            Panda; :attr:`RobotDescription.flange`), OpenCV camera axes, 4x4.
        feature_noise_px: half-width a of the uniform noise [-a, a] px added to each feature.
        seed: seed of the noise generators.
        multisample: render with 4x multisampling (slower, antialiased edges).
        image_noise_sigma: std of the Gaussian noise added to each channel of each pixel of
            the 8-bit image [grey levels], after the blur (the extraction's colour boxes are
            widened by ``NOISE_BOX_SIGMAS`` of it, :mod:`vs_mujoco.perception.sensor`).
        blur_px: std of the Gaussian blur of the image [px] (0: none).
        distortion: the lens's true distortion (OpenCV's k1, k2, p1, p2, k3; normalised
            coordinates): the rendered pinhole image is warped by it.
        distortion_estimate: the distortion the pipeline believes: extracted edge points are
            undistorted with it (and ``intrinsics_estimate``) before the ellipse fit.
        latency_frames: camera frames between the capture of an image and the command
            computed from it.
        drop_probability: probability that a frame's image never arrives (the previous
            command is held for that frame).
        T_hand_camera_estimate: the hand-eye pose the controller believes (4x4; the
            Jacobians and the IK checks use it), ``T_hand_camera`` times the scene's
            ``hand_eye_error``.
        desired_frames: images of the desired view whose features are averaged (the paper:
            one).
        distortion_supersample: under distortion, the pinhole image is rendered at this many
            times the resolution before it is warped (finer edges, a costlier render).
        render_window: how the loop renders the extraction's search windows, one of
            :data:`RENDER_WINDOWS`.
    """

    intrinsics: Intrinsics
    intrinsics_estimate: Intrinsics
    T_hand_camera: np.ndarray
    feature_noise_px: float
    seed: int
    multisample: bool
    image_noise_sigma: float = 0.0
    blur_px: float = 0.0
    distortion: tuple[float, ...] = NO_DISTORTION
    distortion_estimate: tuple[float, ...] = NO_DISTORTION
    latency_frames: int = 0
    drop_probability: float = 0.0
    T_hand_camera_estimate: np.ndarray | None = None
    desired_frames: int = 1
    distortion_supersample: int = 2
    render_window: str = "exact"

    @property
    def T_hand_camera_believed(self) -> np.ndarray:
        """The hand-eye pose (4x4) the controller uses: the estimate, or the true one."""
        return (self.T_hand_camera if self.T_hand_camera_estimate is None
                else self.T_hand_camera_estimate)


@dataclass(frozen=True)
class FeatureConfig:
    """Which image features describe each target (``[features]``; the names of
    :data:`vs_mujoco.geometry.features.FEATURE_SETS`).

    Attributes:
        circle: ``extremes`` (eq. 13, the paper's) or ``moments`` (Table 1).
        sphere: ``inv_m00`` (eq. 18, the paper's) or ``moments`` (Table 1).
    """

    circle: str = "extremes"
    sphere: str = "inv_m00"

    @property
    def label(self) -> str:
        """``circle=<choice>,sphere=<choice>``, for tables and figures."""
        return f"circle={self.circle},sphere={self.sphere}"


@dataclass(frozen=True)
class DesiredConfig:
    """The desired view: joint angles, or the camera displacement from the initial camera frame."""

    q: np.ndarray | None
    rotation_vector: np.ndarray | None  # rad, R = exp([r]x), initial camera frame
    translation: np.ndarray | None  # m, initial camera frame

    @property
    def T_initial_desired(self) -> np.ndarray | None:
        """Desired camera pose in the initial camera frame (4x4), if given as a displacement."""
        if self.rotation_vector is None or self.translation is None:
            return None
        return transform_from_rotvec(self.rotation_vector, self.translation)


@dataclass(frozen=True)
class PlannerConfig:
    """Path-planner settings (Section 4 of the paper). Lengths in metres.

    Attributes:
        sigma, tau: degrees of q(w) and t(w).
        straight_line: keep d = 0 (only the rotation is planned; the paper's first scene).
        segment_length: path length per tracked segment (Sect. 4.3) [m].
        fov_margin_px: targets' ellipses stay this far inside the image border [px].
        depth_margin: targets' nearest depth stays this far beyond their radius [m].
        occlusion: sphere-pair condition: ``exact`` (cone test), ``paper`` (eq. 47, sampled
            only) or ``none``.
        occlusion_margin_px: smallest gap between sphere images [px].
        circle_separation: also keep circle images apart (eq. 47 form, sampled only).
        g_star_margin: g* must exceed this for a plan to be feasible.
        g_star_target: the optimiser stops improving g* past this (keeps paths short).
        max_restarts: random restarts of the optimiser when a start fails.
        check_ik: check that the arm reaches every segment end (joint limits included).
        check_execution: with ``check_ik`` and the trajectory tracker, also execute the plan
            kinematically under the loop's joint command and require the arm to follow it
            and settle on the desired view (:mod:`vs_mujoco.planning.execution_check`). On by
            default: a plan
            the arm would stall on, at a joint limit or near a singular configuration, is
            refused with the reason rather than left to time out (it also refuses some
            plans the arm would have converged on).
        margin_sigmas: the confidence of the execution allowance: the estimate's uncertainty
            enters the image margins at this many standard deviations
            (:mod:`vs_mujoco.planning.allowance`).
        tracking_allowance: the image margin the tracker's deviation from s*(t) may use up,
            as a fraction of the image diagonal (0.01: 4 px at 320 x 240, 10 px at 800 x 600;
            measured on tuning scenes of the hard families: see the documentation).
        require_margin: refuse (``infeasible_plan``) a plan whose thinnest image margin is below
            the execution allowance, instead of running it with a ``thin_margin`` note.
    """

    sigma: int = bounded(2, 1, 6)
    tau: int = bounded(2, 1, 6)
    straight_line: bool = False
    segment_length: float = bounded(0.02, 1e-4, 1.0, unit="m")
    fov_margin_px: float = bounded(10.0, 0.0, 1000.0, unit="px")
    depth_margin: float = bounded(0.05, 0.0, 10.0, unit="m")
    occlusion: str = "exact"
    occlusion_margin_px: float = bounded(2.0, 0.0, 1000.0, unit="px")
    circle_separation: bool = False
    g_star_margin: float = bounded(1e-3, 0.0, 1.0)
    g_star_target: float = bounded(0.1, 0.0, 10.0)
    max_restarts: int = bounded(8, 0, 1000)
    check_ik: bool = True
    check_execution: bool = True
    margin_sigmas: float = bounded(2.0, 0.0, 10.0)
    tracking_allowance: float = bounded(0.01, 0.0, 1.0)
    require_margin: bool = False


@dataclass(frozen=True)
class ControllerConfig:
    """IBVS tracking settings (Section 4.3). Gain in 1/s, rate in Hz, times in s.

    Attributes:
        gain: lambda of eq. (56).
        threshold_px: the final view is reached when the mean error of the last
            ``converge_frames`` frames is below this in every feature [px].
        segment_threshold_px: an intermediate s_i* is passed when the largest error is below
            this [px] (the paper uses 1 px for all; noise makes that slow mid-path); at least
            ``threshold_px``.
        converge_frames: frames averaged for the final convergence test.
        camera_rate_hz: frames per simulated second, at most the physics rate (500 Hz); the
            physics steps in between. ``time_limit x camera_rate_hz`` is at most MAX_FRAMES.
        time_limit: simulated time before the run ends with ``timeout``.
        interaction: L^ of the controller (``current``, ``desired`` or ``mean``).
        damping: damped-least-squares damping of the Jacobian inverse.
        ibvs_damping_px: mu of the feedback's damped least squares [px per unit twist] in
            trajectory tracking (the planned and straight strategies, final convergence
            included): a direction of camera motion that moves the image by sigma px per m/s
            (or rad/s) gets sigma / (sigma^2 + mu^2) of the error instead of 1 / sigma, so
            feature noise along poorly observable directions does not become camera jitter
            (no px of error commands more than gain / (2 mu)). The equilibrium is that of the
            plain law (D L)^T e = 0; only the approach along weak directions is slower.
            Classical IBVS and segments mode use the plain least squares of eq. (56). 0: the
            plain law throughout. Default 20 (the documentation explains the choice).
        tracking: ``trajectory`` (default): follow s*(t) of the time-parametrised path with
            feed-forward (:mod:`vs_mujoco.planning.trajectory`); ``segments``: the paper's Sect.
            4.3,
            s_i* in turn.
        time_law: ``optimal`` (default): the time-optimal time law by toppra
            (:mod:`vs_mujoco.planning.time_law`); ``pass``: the forward-backward pass over the
            path's grid, without the curvature term of the joint accelerations.
        max_camera_speed, max_camera_rotation_speed: the time law's camera speed limits
            [m/s, rad/s]. By default the robot's published Cartesian limits
            (:attr:`vs_mujoco.scene.robots.RobotDescription.camera_limits`, filled in by the
            loader; the defaults here are the Panda's, 1.7 m/s, 2.5 rad/s; the UR5 has none,
            so only its joint limits bind): a scene sets lower ones to go slower.
        max_camera_acceleration, max_camera_angular_acceleration: its acceleration limits
            [m/s^2, rad/s^2] (tangential). By default the robot's (the Panda's: 13 m/s^2,
            25 rad/s^2).
        joint_velocity_fraction, joint_acceleration_fraction: the time law keeps the joint
            rates along the path within these fractions of the arm's limits (0.8 and 0.5 by
            default); the rest is kept for the feedback term.
        hold_error_px: trajectory mode: above this largest error the time law slows, and at
            twice it holds (path following) [px].
        feature_filter: ``none`` (default) or ``alpha_beta``: the measured features filtered
            in feature space by a constant-velocity alpha-beta filter before the law. (On the
            paper scenes at gain 2 it lowers the final error; on random scenes at gain 3 its
            lag can keep the final convergence chattering: see the documentation.)
        filter_alpha, filter_beta: its gains (position, velocity), in (0, 1].
    """

    gain: float = bounded(2.0, 0.0, 100.0, lo_open=True, unit="1/s")
    threshold_px: float = bounded(1.0, 0.0, 1000.0, lo_open=True, unit="px")
    segment_threshold_px: float = bounded(3.0, 0.0, 1000.0, lo_open=True, unit="px")
    converge_frames: int = bounded(5, 1, 10_000)
    camera_rate_hz: float = bounded(30.0, 1.0, PHYSICS_RATE_HZ, unit="Hz")
    time_limit: float = bounded(60.0, 0.0, 3600.0, lo_open=True, unit="s")
    interaction: str = "current"
    damping: float = bounded(1e-3, 0.0, 1.0)
    ibvs_damping_px: float = bounded(20.0, 0.0, 1e4, unit="px")
    tracking: str = "trajectory"
    time_law: str = "optimal"
    max_camera_speed: float = bounded(1.7, 0.0, 2.0, lo_open=True, unit="m/s")
    max_camera_rotation_speed: float = bounded(2.5, 0.0, 5.0, lo_open=True, unit="rad/s")
    max_camera_acceleration: float = bounded(13.0, 0.0, 20.0, lo_open=True, unit="m/s^2")
    max_camera_angular_acceleration: float = bounded(25.0, 0.0, 50.0, lo_open=True,
                                                     unit="rad/s^2")
    joint_velocity_fraction: float = bounded(0.8, 0.0, 1.0, lo_open=True)
    joint_acceleration_fraction: float = bounded(0.5, 0.0, 1.0, lo_open=True)
    hold_error_px: float = bounded(10.0, 0.0, 1000.0, lo_open=True, unit="px")
    feature_filter: str = "none"
    filter_alpha: float = bounded(0.5, 0.0, 1.0, lo_open=True)
    filter_beta: float = bounded(0.1, 0.0, 1.0, lo_open=True)


@dataclass(frozen=True)
class EstimationConfig:
    """Virtual visual servoing settings (Section 3).

    Attributes:
        gain: lambda of eq. (12) per iteration (the virtual camera moves by exp(T) each step).
        max_iterations: per start.
        threshold_px: the paper's stop: largest feature error below this [px].
        interaction: which L^ (``current``, ``desired`` or ``mean``).
        prior_noise_m: std [m] of the Gaussian perturbation of the target model's centres and
            radii (the paper's "approximately known" model); 0 uses the true model.
        restarts: extra starts from random poses about the targets, to detect ambiguity.
        refine: after the threshold is met, go on with Gauss-Newton steps to the
            least-squares optimum (more accurate than stopping at 1 px).
        accept_px: a start whose final largest residual is above this is not converged.
    """

    gain: float = bounded(0.5, 0.0, 2.0, lo_open=True)
    max_iterations: int = bounded(500, 1, 1_000_000)
    threshold_px: float = bounded(1.0, 0.0, 1000.0, lo_open=True, unit="px")
    interaction: str = "current"
    prior_noise_m: float = bounded(0.0, 0.0, 1.0, unit="m")
    restarts: int = bounded(8, 0, 1000)
    refine: bool = True
    accept_px: float = bounded(2.0, 0.0, 1000.0, lo_open=True, unit="px")


@dataclass(frozen=True)
class Scene:
    """A validated scene. Immutable; arrays are copies owned by the scene.

    ``robot`` is the arm (``[robot] model``); ``initial_q`` has one angle per arm joint [rad].
    """

    path: Path
    name: str
    description: str
    camera: CameraConfig
    targets: tuple[Target, ...]
    obstacles: tuple[Obstacle, ...]
    initial_q: np.ndarray
    desired: DesiredConfig
    planner: PlannerConfig
    controller: ControllerConfig
    estimation: EstimationConfig
    sha256: str = field(default="")
    features: FeatureConfig = field(default_factory=FeatureConfig)
    robot: RobotDescription = DEFAULT_ROBOT


def layout_for(targets: Sequence[Target], features: FeatureConfig) -> FeatureLayout:
    """The feature layout of ``targets`` under a scene's ``[features]`` choice."""
    choice = {"circle": features.circle, "sphere": features.sphere}
    return FeatureLayout.build([t.name for t in targets],
                               [feature_kind(t.kind, choice[t.kind]) for t in targets])


def default_layout(targets: Sequence[Target]) -> FeatureLayout:
    """The paper's features: eq. (13) for circles, eq. (18) for spheres."""
    return layout_for(targets, FeatureConfig())
