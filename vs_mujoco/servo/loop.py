"""The closed loop (the paper's Section 4.3): render -> extract -> IBVS -> joints -> physics.

Every camera frame is rendered by MuJoCo from the arm's current state, the features are
extracted from that image (:mod:`vs_mujoco.perception.extraction`) and normalised with the
*estimated*
intrinsics, the IBVS law (:mod:`vs_mujoco.servo.control`) turns the error to the current planned
features into a camera twist, Pinocchio's Jacobian at the measured joint state turns it into
joint velocities, and MuJoCo's dynamics run for one camera period. The true camera pose is
logged for evaluation only; the loop never reads it.

Tracking (:class:`Reference`): the planned features s_i* at w_i = i / num_seg are followed in
turn. The paper moves to the next when the largest error is below 1 px; with feature noise
that is rarely met mid-path, so intermediate segments are passed at
``controller.segment_threshold_px``, and the final one (the measured desired view itself) is
converged when the largest error of the mean of the last ``controller.converge_frames`` errors
is below ``controller.threshold_px``.

L^ (``controller.interaction``): ``current`` (default) -- the measured ellipses with the planes
and depths of the plan at the current segment; ``desired`` -- L at the planned features of the
current segment; ``mean`` -- their mean.

Latency and frame drops (``camera.latency_frames``, ``camera.drop_probability``): each
frame's image is extracted when it is rendered (the record's ellipses and margins are of that
image), but the law acts on the measurement of ``latency_frames`` frames before (the record's
``capture_frame``); a dropped image never arrives. On a frame without a new measurement the
previous twist is held, through the joint command and its limits (at the start: a zero
twist; the joint command's null-space motion goes on).

Every end is safe: the status is decided at one frame (``LoopResult.frame``), then the arm
brakes to rest within its acceleration and jerk limits, still rendered and recorded (the
record's ``braking`` frames), and the last recorded command is zero. Statuses:
``converged``; ``target_lost`` (a target not cleanly visible: not visible, cut by the border,
occluded, too small); ``timeout`` (``controller.time_limit`` of simulated time); ``diverged``
(the error grew past ``DIVERGENCE_PX``, or the error, the interaction matrix, the Jacobian or
the command was not finite: nothing non-finite is ever sent); ``interrupted`` (SIGINT or
SIGTERM); ``error`` (an unexpected exception inside a frame; the message names it).
"""

from __future__ import annotations

import signal
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vs_mujoco.exceptions import ControlError
from vs_mujoco.geometry.features import FeatureLayout, add_uniform_noise
from vs_mujoco.geometry.projection import Projection, ellipse_gap_px
from vs_mujoco.geometry.targets import (
    choose_interaction,
    ellipse_margin_px,
    interaction_with_planes,
    stacked_features,
)
from vs_mujoco.perception.extraction import (
    STATUSES,
    Detection,
    detect_targets,
    measured_features,
    search_windows,
    window_motion_px,
)
from vs_mujoco.scene.settings import Scene
from vs_mujoco.servo import signals
from vs_mujoco.servo.control import JointCommand, ibvs_twist
from vs_mujoco.servo.evaluation import (
    ellipse_rows,
    fov_margins_px,
    sphere_gaps_px,
    true_features_px,
)
from vs_mujoco.servo.records import Status
from vs_mujoco.servo.reference import AlphaBetaFilter, Reference, Tracker
from vs_mujoco.sim.robot import PANDA_ACCELERATION_LIMITS, PANDA_JERK_LIMITS, Kinematics
from vs_mujoco.sim.simulation import Simulation

__all__ = ["DIVERGENCE_PX", "RECORD_FIELDS", "LoopResult", "measured_margins", "next_windows",
           "servo_loop"]

DIVERGENCE_PX = 400.0

#: The search window of the next frame's extraction: the ellipses' boxes grown by this many px
#: plus WINDOW_MOTION_FACTOR times their largest motion over the last frame. A window too small
#: costs a second, whole-image search, never a different result (extraction.detect_targets).
WINDOW_MARGIN_PX = 12.0
WINDOW_MOTION_FACTOR = 3.0


def next_windows(previous: list[Detection] | None, current: list[Detection],
                 shape: tuple[int, ...], colors
                 ) -> list[tuple[int, int, int, int]] | None:
    """The next frame's search windows (:func:`~vs_mujoco.perception.extraction.search_windows`;
    image
    px): the ``current`` ellipses' boxes grown by ``WINDOW_MARGIN_PX`` plus
    ``WINDOW_MOTION_FACTOR`` times their motion since ``previous`` (none on the first frame),
    the targets' ``colors`` sharing windows; None: the whole image."""
    motion = 0.0 if previous is None else window_motion_px(previous, current)
    return search_windows(current, shape, WINDOW_MARGIN_PX + WINDOW_MOTION_FACTOR * motion,
                          colors)


@dataclass
class LoopResult:
    """The outcome of a closed-loop run.

    Attributes:
        status: ``converged``, ``target_lost``, ``timeout``, ``diverged``, ``interrupted`` or
            ``error``.
        message: what happened (target, status, frame) when it did not converge.
        frame: the frame where the status was decided; the braking frames follow it.
        record: per-frame arrays (see :data:`RECORD_FIELDS`).
        wall_time_s: wall time of the loop.
        stage_time_s: wall time per stage: render, extract, control (features, L, IBVS,
            Jacobian, joint command), physics, record (logging the frame), video (the
            on_frame callback); and evaluation: the ground truth and measured margins
            computed after the loop (not in the loop's wall time).
        largest_sphere_px: the largest semi-axis [px] of a sphere's extracted ellipse.
    """

    status: Status
    message: str
    frame: int
    record: dict[str, np.ndarray]
    wall_time_s: float
    stage_time_s: dict[str, float] = field(default_factory=dict)
    largest_sphere_px: float = 0.0

    @property
    def frames(self) -> int:
        return len(self.record["t"])


#: Per-frame record: name -> description (N frames, F features, M targets).
RECORD_FIELDS = {
    "t": "(N,) simulated time since the loop started [s]",
    "q": "(N, 7) joint positions [rad]",
    "qdot_cmd": "(N, 7) commanded joint velocities [rad/s]",
    "T_world_camera": "(N, 4, 4) true camera pose, world frame, OpenCV axes (evaluation only)",
    "features_measured_px": "(N, F) the measured features the command used, px (NaN when a "
                            "target is lost or no image arrived)",
    "features_true_px": "(N, F) analytic features from the true pose and true K, px",
    "features_desired_px": "(N, F) the current segment's desired features, px",
    "ellipses_px": "(N, M, 5) the ellipses extracted from this frame's image [xc, yc, mu20, "
                   "mu11, mu02], px (undistorted under lens distortion; NaN: none)",
    "segment": "(N,) index i of the current desired features s_i* (trajectory: the nearest)",
    "reference_time": "(N,) the trajectory reference's time tau [s] (0 in segments mode)",
    "target_status": "(N, M) extraction status code per target, index into STATUSES",
    "error_px": "(N,) largest |measured - desired| feature error [px]",
    "fov_margin_px": "(N,) smallest distance of a measured ellipse to the border [px]",
    "occlusion_gap_px": "(N,) smallest gap between measured sphere images [px] (NaN: < 2)",
    "twist": "(N, 6) commanded camera twist [v (m/s), omega (rad/s)], camera frame",
    "joint_limit_margin": "(N,) smallest distance to a joint limit [rad]",
    "jacobian_smin": "(N,) smallest singular value of the camera Jacobian at q (after the loop)",
    "command_scale": "(N,) factor the joint command was scaled by to meet the limits (when "
                     "it was blended from the previous command instead: the new one's share)",
    "braking": "(N,) True once the run has ended and the arm brakes to rest",
    "capture_frame": "(N,) the frame whose image the command used (camera.latency_frames "
                     "before; -1: no image had arrived, the previous twist was held)",
}


#: record fields computed after the loop from the logged poses and ellipses (evaluation).
EVALUATION_FIELDS = ("features_true_px", "fov_margin_px", "occlusion_gap_px", "jacobian_smin")


def evaluation_fields(record: dict[str, np.ndarray], scene: Scene, layout: FeatureLayout,
                      kin: Kinematics) -> dict[str, np.ndarray]:
    """The :data:`EVALUATION_FIELDS` of a record, from its ``T_world_camera``, ``ellipses_px``
    (true K) and ``q``: the same values the per-frame :func:`measured_margins`, the analytic
    projection and the Jacobian give, over all frames at once."""
    intr = scene.camera.intrinsics
    E = record["ellipses_px"].reshape(len(record["t"]), len(scene.targets), 5)
    return {"features_true_px": true_features_px(
                record["T_world_camera"].reshape(-1, 4, 4), scene.targets, layout, intr),
            "fov_margin_px": fov_margins_px(E, intr),
            "occlusion_gap_px": sphere_gaps_px(E, [t.kind for t in scene.targets]),
            "jacobian_smin": np.array([kin.jacobian_smin(q) for q in record["q"]])}


def largest_semi_axis_px(ellipses: np.ndarray) -> float:
    """The largest semi-axis [px] among ellipse rows (..., 5) ``[xc, yc, mu20, mu11, mu02]``
    (NaN rows skipped; 0 without any): the square root of the larger eigenvalue of the shape
    matrix."""
    E = np.asarray(ellipses, dtype=float).reshape(-1, 5)
    E = E[~np.isnan(E[:, 0])]
    if not len(E):
        return 0.0
    a, b, c = E[:, 2], E[:, 3], E[:, 4]
    return float(np.sqrt(np.max(0.5 * (a + c) + np.sqrt(0.25 * (a - c) ** 2 + b * b))))


def measured_margins(dets: list[Detection], intr, kinds: list[str]) -> tuple[float, float]:
    """(FOV margin [px], smallest sphere-image gap [px]) measured on the extracted ellipses of
    one frame (the reference for :func:`evaluation_fields`)."""
    ok = [d for d in dets if d.ellipse_px is not None]
    if not ok:
        return float("nan"), float("nan")
    fov = min(ellipse_margin_px(d.ellipse_px, intr) for d in ok if d.ellipse_px is not None)
    sph = [d.ellipse_px for d, k in zip(dets, kinds, strict=True)
           if k == "sphere" and d.ellipse_px is not None]
    gap = min((ellipse_gap_px(sph[a], sph[b]) for a in range(len(sph))
               for b in range(a)), default=float("nan"))
    return fov, gap


def servo_loop(sim: Simulation, scene: Scene, kin: Kinematics, ref: Reference,
               layout: FeatureLayout, rng: np.random.Generator, *,
               noise_px: float | None = None,
               on_frame: Callable[[int, np.ndarray, list[Detection], dict], None] | None = None,
               progress: Callable[[int, int], None] | None = None) -> LoopResult:
    """Run the closed loop from the simulation's current state until convergence or a fault.

    Every way the loop ends (convergence, a fault, the time limit, SIGINT/SIGTERM noted by
    :mod:`vs_mujoco.servo.signals`, an exception inside a frame) decides the status at one frame and
    then brakes the arm to rest within its acceleration and jerk limits
    (:meth:`JointCommand.brake`), still rendering and recording; the record's last command is
    zero. Each command is what was sent for the interval to the next frame, whose length is a
    whole number of physics steps (the controller uses the real spacing, not 1 / rate).

    Args:
        ref: the features to follow (:func:`make_reference`).
        layout: the feature layout of the scene's targets (their order).
        noise_px: feature noise half-width (default: the scene's).
        on_frame: called each frame with (frame, image, detections, frame record) (video).
        progress: called with (segment, num_seg) each frame.
    """
    with signals.deferred():
        return _servo_loop(sim, scene, kin, ref, layout, rng, noise_px, on_frame, progress)


def _servo_loop(sim, scene, kin, ref, layout, rng, noise_px, on_frame, progress) -> LoopResult:
    cfg = scene.controller
    intr_est = scene.camera.intrinsics_estimate
    noise = scene.camera.feature_noise_px if noise_px is None else noise_px
    period = 1.0 / cfg.camera_rate_hz
    tracker = Tracker(ref, cfg)
    # trajectory tracking (planned, straight): the self-motion through the exact null-space
    # projector; classical IBVS and segments mode keep the damped inverse's (JointCommand)
    cmd = JointCommand(kin.q_lower, kin.q_upper, kin.v_max, PANDA_ACCELERATION_LIMITS,
                       PANDA_JERK_LIMITS, damping=cfg.damping, jacobian=kin.camera_jacobian,
                       exact_null_space=tracker.timed)
    rec: dict[str, list] = {k: [] for k in RECORD_FIELDS}
    window: deque[np.ndarray] = deque(maxlen=max(1, cfg.converge_frames))
    filt = (AlphaBetaFilter(cfg.filter_alpha, cfg.filter_beta)
            if cfg.feature_filter == "alpha_beta" else None)
    status: Status | None = None
    message, end_frame = "", -1
    stage = dict.fromkeys(("render", "extract", "control", "physics", "record", "video"), 0.0)
    t_start = time.perf_counter()
    t_sim0 = sim.time
    t_prev_cmd = None  # simulated time of the previous command
    # braking lasts at most max(v_max / a_max) plus a few frames; bound it in any case
    max_brake = int(np.ceil(np.max(kin.v_max / PANDA_ACCELERATION_LIMITS) / period)) + 5
    frame = 0
    prev_dets: list[Detection] | None = None
    search = None  # the extraction's search window per target
    colors = [t.color for t in scene.targets]
    # the sensor's latency and frame drops: what was captured, and when it arrives
    latency = scene.camera.latency_frames
    inbox: deque[tuple[int, list[Detection], np.ndarray] | None] = deque(maxlen=latency + 1)
    drop_rng = (np.random.default_rng([scene.camera.seed, 0xD5])
                if scene.camera.drop_probability > 0 else None)
    held_twist = np.zeros(6)  # the twist held while no image arrives
    err = np.full(layout.size, np.nan)
    while True:
        t0 = time.perf_counter()
        q = sim.q
        img = sim.render_camera()
        t1 = time.perf_counter()
        dets = detect_targets(img, scene.targets, windows=search,
                              options=sim.extraction_options)
        search = next_windows(prev_dets, dets, img.shape, colors)
        prev_dets = dets
        t2 = time.perf_counter()
        now = sim.time - t_sim0
        n_steps = sim.steps_for(t_sim0 + (frame + 1) * period - sim.time)
        dt_next = n_steps * sim.timestep
        dt_prev = dt_next if t_prev_cmd is None else sim.time - t_prev_cmd
        s = np.full(layout.size, np.nan)
        twist = np.zeros(6)
        qd = None
        s_star, _, row_k = tracker.desired()
        capture = -1
        running = status is None
        try:
            if all(d.ok for d in dets):
                s = add_uniform_noise(measured_features(dets, layout, intr_est), layout,
                                      intr_est, noise, rng)
            dropped = drop_rng is not None and drop_rng.random() < scene.camera.drop_probability
            inbox.append(None if dropped else (frame, dets, s))
            arrived = inbox[0] if len(inbox) > latency else None
            if arrived is None:  # nothing new: hold the previous twist (at start: none)
                s = np.full(layout.size, np.nan)
                if status is None:
                    status, message, twist, qd = _hold(frame, now, held_twist, q, kin, cmd,
                                                       cfg, dt_next, dt_prev)
            else:
                capture, used, s = arrived
                lost = [d for d in used if not d.ok]
                err = np.full(layout.size, np.nan)
                if not lost:
                    if filt is not None:
                        s = filt(s, dt_prev)
                    err = layout.pixel_error(s, s_star, intr_est)
                if status is None:
                    status, message, twist, qd, err = _control(
                        frame, now, lost, s, err, tracker, window, layout, used, q, kin, cmd,
                        cfg, intr_est, dt_next, dt_prev)
                    held_twist = twist
                s_star, _, row_k = tracker.desired()  # after any segment passing
            if running:
                if status is None and (signum := signals.poll()) is not None:
                    status = Status.INTERRUPTED
                    message = (f"{signal.Signals(signum).name} at frame {frame} "
                               f"(t = {now:.2f} s)")
                    qd = None
                if status is not None:
                    end_frame = frame
                if qd is None or status is not None:
                    twist = np.zeros(6)
        except Exception as e:  # a fault inside the frame: end the run, keep the record
            if status is None:
                status, end_frame = Status.ERROR, frame
                message = f"frame {frame}: {type(e).__name__}: {e}"
            qd, twist = None, np.zeros(6)
        braking = status is not None
        if braking:
            qd = cmd.brake(dt_prev)
        t3 = time.perf_counter()
        emax = float(np.max(np.abs(err))) if np.all(np.isfinite(err)) else float("nan")
        # --- the record (the true pose for evaluation only; the evaluation fields are
        # computed from it and from the measured ellipses after the loop)
        row = {"t": now, "q": q, "qdot_cmd": qd, "T_world_camera": sim.camera_pose(),
               "features_measured_px": layout.to_pixels(s, intr_est),
               "features_desired_px": layout.to_pixels(s_star, intr_est),
               "ellipses_px": ellipse_rows(dets),
               "segment": row_k, "reference_time": tracker.tau,
               "target_status": [STATUSES.index(d.status) for d in dets],
               "error_px": emax,
               "twist": twist, "joint_limit_margin": kin.limit_margin(q),
               "command_scale": cmd.last_scale, "braking": braking, "capture_frame": capture}
        for k, v in row.items():
            rec[k].append(v)
        t4 = time.perf_counter()
        try:
            if on_frame is not None:
                on_frame(frame, img, dets, row)
            if progress is not None:
                progress(row_k, ref.num_seg)
        except Exception as e:  # the video or progress display failed: end the run safely
            if status is None:
                status, end_frame = Status.ERROR, frame
                message = f"frame {frame}: output failed: {type(e).__name__}: {e}"
        stage["render"] += t1 - t0
        stage["extract"] += t2 - t1
        stage["control"] += t3 - t2
        stage["record"] += t4 - t3
        stage["video"] += time.perf_counter() - t4
        if braking and (not np.any(qd) or frame - end_frame >= max_brake):
            break
        if not braking:
            tracker.advance(dt_next, emax)
        t5 = time.perf_counter()
        try:
            sim.step(qd, nstep=n_steps)
        except Exception as e:  # the physics failed: nothing more can be commanded
            if status is None:
                status, end_frame = Status.ERROR, frame
            message += f"; physics failed at frame {frame}: {type(e).__name__}: {e}"
            break
        t_prev_cmd = sim.time - dt_next
        stage["physics"] += time.perf_counter() - t5
        frame += 1
    sim.stop()
    t_eval = time.perf_counter()
    record = {k: np.array(v) for k, v in rec.items() if k not in EVALUATION_FIELDS}
    record.update(evaluation_fields(record, scene, layout, kin))
    record = {k: record[k] for k in RECORD_FIELDS}
    spheres = [i for i, t in enumerate(scene.targets) if t.kind == "sphere"]
    largest_sphere = largest_semi_axis_px(
        record["ellipses_px"].reshape(-1, len(scene.targets), 5)[:, spheres])
    stage["evaluation"] = time.perf_counter() - t_eval
    if record["qdot_cmd"].size and np.any(record["qdot_cmd"][-1]):
        message += "; the arm was stopped with the last recorded command not yet zero"
    assert status is not None  # the loop only ends with a status
    return LoopResult(status, message, end_frame, record, t_eval - t_start, stage,
                      largest_sphere)


def _control(frame, now, lost, s, err, tracker, window, layout, dets, q, kin, cmd, cfg,
             intr_est, dt_next, dt_prev):
    """One frame of the law: (status or None, message, twist, joint command or None, the
    error to the current desired features)."""
    if lost:
        return Status.TARGET_LOST, (f"frame {frame} (t = {now:.2f} s): " + ", ".join(
            f"target {d.name!r} {d.status}" for d in lost)), np.zeros(6), None, err
    if not np.all(np.isfinite(err)):
        return (Status.DIVERGED, f"frame {frame}: the feature error is not finite", np.zeros(6),
                None, err)
    err = tracker.pass_segments(s, err, layout, intr_est, window)
    if tracker.final:
        window.append(err.copy())
    emax = float(np.max(np.abs(err)))
    if emax > DIVERGENCE_PX:
        return (Status.DIVERGED, f"frame {frame}: feature error {emax:.1f} px", np.zeros(6),
                None, err)
    if tracker.final and len(window) == window.maxlen and \
            np.max(np.abs(np.mean(window, axis=0))) < cfg.threshold_px:
        return Status.CONVERGED, "", np.zeros(6), None, err
    if now + 0.5 * dt_next >= cfg.time_limit:
        return (Status.TIMEOUT, f"time limit {cfg.time_limit} s reached at frame {frame}",
                np.zeros(6), None, err)
    s_star, s_rate, k = tracker.desired()
    cmd.posture = tracker.posture()
    cmd.posture_rate = tracker.posture_rate()
    try:
        L = _interaction(cfg.interaction, dets, tracker.ref.projections[k], layout, intr_est)
        # the trajectory tracker's feedback is damped along poorly observable directions (the
        # final convergence too: the equilibrium is the plain law's); classical IBVS and the
        # paper's segments use the plain law of eq. (56)
        mu = cfg.ibvs_damping_px if tracker.timed else 0.0
        # the feed-forward is the planned camera twist itself: solving it from ds*/dt through
        # the measured L^ instead gave 0.65 m/s where 0.1 was planned on two rings, whose L^
        # is ill-conditioned along the path (rotation_circles_08328: a singular arm, timeout)
        ff = tracker.planned_twist()
        twist, _ = ibvs_twist(s, s_star, L, cfg.gain, layout, intr_est,
                              s_rate if ff is None else None, tracker.rate, mu)
        if ff is not None:
            twist = twist + ff
        qd = cmd(kin.camera_jacobian(q), twist, q, dt_next, dt_prev)
    except ControlError as e:
        return Status.DIVERGED, f"frame {frame}: {e}", np.zeros(6), None, err
    return None, "", twist, qd, err


def _hold(frame, now, twist, q, kin, cmd, cfg, dt_next, dt_prev):
    """A frame without a new image (latency, a dropped frame): (status or None, message,
    twist, joint command) with the previous twist held, through the same joint command (its
    limits still apply)."""
    if now + 0.5 * dt_next >= cfg.time_limit:
        return (Status.TIMEOUT, f"time limit {cfg.time_limit} s reached at frame {frame}",
                np.zeros(6), None)
    try:
        return None, "", twist, cmd(kin.camera_jacobian(q), twist, q, dt_next, dt_prev)
    except ControlError as e:
        return Status.DIVERGED, f"frame {frame}: {e}", np.zeros(6), None


def _interaction(which: str, dets: list[Detection], ref_projs: list[Projection],
                 layout: FeatureLayout, intr) -> np.ndarray:
    """L^ of the controller: the measured ellipses (normalised with ``intr``) with the
    reference's planes, the reference's own L, or their mean."""
    return choose_interaction(
        which,
        lambda: interaction_with_planes([d.ellipse_px.to_normalised(intr) for d in dets
                                         if d.ellipse_px is not None], ref_projs, layout),
        lambda: stacked_features(ref_projs, layout)[1])
