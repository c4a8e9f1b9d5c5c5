"""The servo loop's state (:func:`vs_mujoco.servo.loop.servo_loop`): what stays fixed over a
run (:class:`LoopContext`), what it carries from frame to frame (:class:`LoopState`), one
frame's values, from its image to its command (:class:`FrameState`), and the run's start
(:func:`start_loop`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.features import FeatureLayout
from vs_mujoco.perception.extraction import Detection
from vs_mujoco.scene.settings import ControllerConfig, Scene
from vs_mujoco.servo.control import JointCommand
from vs_mujoco.servo.frame_record import RECORD_FIELDS
from vs_mujoco.servo.records import Status
from vs_mujoco.servo.reference import AlphaBetaFilter, Reference, Tracker
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.simulation import Simulation

__all__ = ["Capture", "FrameState", "LoopContext", "LoopState", "Window", "start_loop"]

#: a search window per target (x0, y0, x1, y1), image px, half-open
Window = tuple[int, int, int, int]
#: a captured measurement: (its frame, its detections, its features (F,), normalised)
Capture = tuple[int, list[Detection], np.ndarray]


@dataclass(frozen=True)
class LoopContext:
    """What stays fixed over a run: the simulation, scene, kinematics and feature layout, the
    joint command (its history changes, the object does not), the controller settings and
    what the loop derives from the scene once.

    Attributes:
        intr_est: the estimated intrinsics the features are normalised with.
        period: the camera period [s].
        noise_px: feature noise half-width [px]; ``rng`` draws it.
        filt: the measured features' filter, or None.
        drop_rng: draws the frame drops (None: no drops).
        t_sim0: the simulated time [s] when the loop started.
        max_brake: the most frames the braking may last.
        colors: the targets' colours (targets of one colour share search windows).
        on_frame, progress: the callbacks of :func:`servo_loop`.
    """

    sim: Simulation
    scene: Scene
    kin: Kinematics
    layout: FeatureLayout
    cmd: JointCommand
    cfg: ControllerConfig
    intr_est: Intrinsics
    period: float
    noise_px: float
    rng: np.random.Generator
    filt: AlphaBetaFilter | None
    drop_rng: np.random.Generator | None
    t_sim0: float
    max_brake: int
    colors: list[tuple[float, float, float]]
    on_frame: Callable[[int, np.ndarray, list[Detection], dict], None] | None
    progress: Callable[[int, int], None] | None


@dataclass
class LoopState:
    """What the loop carries from one frame to the next.

    Attributes:
        tracker: which reference row is tracked.
        window: the last errors (F,) [px] to the final features (the convergence test).
        inbox: the measurements captured and not yet arrived (None: a dropped image).
        err: (F,) the last error [px] to the current desired features (NaN: none).
        frame: the frame index.
        status, message, end_frame: how and where the run ended (None, "", -1 until then).
        t_prev_cmd: the simulated time [s] of the previous command (None before the first).
        prev_dets, search: the previous frame's detections and the search windows they give.
        held_twist: (6,) the twist held while no image arrives.
        err0_px: the first commanded frame's largest feature error [px] (None before it).
        rows: the record so far, per field of ``RECORD_FIELDS``.
        stage: the wall time [s] spent per stage.
        failed_callbacks, warnings: the callbacks that failed (not called again) and why.
    """

    tracker: Tracker
    window: deque[np.ndarray]
    inbox: deque[Capture | None]
    err: np.ndarray
    rows: dict[str, list]
    stage: dict[str, float]
    frame: int = 0
    status: Status | None = None
    message: str = ""
    end_frame: int = -1
    t_prev_cmd: float | None = None
    prev_dets: list[Detection] | None = None
    search: list[Window] | None = None
    held_twist: np.ndarray = field(default_factory=lambda: np.zeros(6))
    err0_px: float | None = None
    failed_callbacks: set[str] = field(default_factory=set)
    warnings: list[str] = field(default_factory=list)


@dataclass
class FrameState:
    """One frame, from its image to its command.

    Attributes:
        q: (7,) the measured joints [rad]; ``img`` the image, ``dets`` its detections.
        now: the simulated time since the loop started [s].
        n_steps, dt_next: the physics steps to the next frame and their duration [s].
        dt_prev: the time since the previous command [s].
        s_star, row_k: the current desired features (F,) and the index of their row.
        s: (F,) the measured features the command uses (NaN: none).
        twist, qd: the camera twist (6,) and the joint command (7,) [rad/s] (None: none).
        capture: the frame whose image the command used (-1: none arrived).
        braking: the run has ended and the arm brakes.
        render_kind, rendered_px: what was rendered for the frame's extraction
            (:data:`~vs_mujoco.sim.windowed.RENDER_KINDS`) and how many pixels.
    """

    q: np.ndarray
    img: np.ndarray
    dets: list[Detection]
    now: float
    n_steps: int
    dt_next: float
    dt_prev: float
    s_star: np.ndarray
    row_k: int
    s: np.ndarray
    twist: np.ndarray = field(default_factory=lambda: np.zeros(6))
    qd: np.ndarray | None = None
    capture: int = -1
    braking: bool = False
    render_kind: str = "full"
    rendered_px: int = 0


def start_loop(sim: Simulation, scene: Scene, kin: Kinematics, ref: Reference,
               layout: FeatureLayout, rng: np.random.Generator, noise_px: float | None = None,
               on_frame: Callable[[int, np.ndarray, list[Detection], dict], None] | None = None,
               progress: Callable[[int, int], None] | None = None
               ) -> tuple[LoopContext, LoopState]:
    """The run's fixed context and its state before frame 0
    (:func:`~vs_mujoco.servo.loop.servo_loop`'s arguments); each frame is then
    :func:`~vs_mujoco.servo.loop.open_frame` and :func:`~vs_mujoco.servo.loop.close_frame`, and
    :func:`~vs_mujoco.servo.loop.finish_loop` the result
    (:class:`vs_mujoco.servo.stepper.ServoStepper` runs them one at a time)."""
    cfg = scene.controller
    period = 1.0 / cfg.camera_rate_hz
    tracker = Tracker(ref, cfg)
    # trajectory tracking (planned, straight): the self-motion through the exact null-space
    # projector; classical IBVS and segments mode keep the damped inverse's (JointCommand)
    cmd = JointCommand(kin.q_lower, kin.q_upper, kin.v_max, kin.a_max,
                       kin.j_max, damping=cfg.damping, jacobian=kin.camera_jacobian,
                       exact_null_space=tracker.timed)
    cam = scene.camera
    ctx = LoopContext(
        sim=sim, scene=scene, kin=kin, layout=layout, cmd=cmd, cfg=cfg,
        intr_est=cam.intrinsics_estimate, period=period,
        noise_px=cam.feature_noise_px if noise_px is None else noise_px, rng=rng,
        filt=(AlphaBetaFilter(cfg.filter_alpha, cfg.filter_beta)
              if cfg.feature_filter == "alpha_beta" else None),
        # the sensor's frame drops (its latency: the inbox's length)
        drop_rng=(np.random.default_rng([cam.seed, 0xD5]) if cam.drop_probability > 0
                  else None),
        t_sim0=sim.time,
        # braking lasts at most max(v_max / a_max) plus a few frames; bound it in any case
        max_brake=int(np.ceil(np.max(kin.v_max / kin.a_max) / period)) + 5,
        colors=[t.color for t in scene.targets], on_frame=on_frame, progress=progress)
    st = LoopState(
        tracker=tracker, window=deque(maxlen=max(1, cfg.converge_frames)),
        inbox=deque(maxlen=cam.latency_frames + 1), err=np.full(layout.size, np.nan),
        rows={k: [] for k in RECORD_FIELDS},
        stage=dict.fromkeys(("render", "extract", "control", "physics", "record", "video"),
                            0.0))
    return ctx, st
