"""The closed loop (the paper's Section 4.3): render -> extract -> IBVS -> joints -> physics.

Every camera frame is rendered by MuJoCo from the arm's current state, the features are
extracted from that image (:mod:`vs_mujoco.perception.extraction`) and normalised with the
*estimated* intrinsics, the IBVS law (:mod:`vs_mujoco.servo.control`) turns the error to the
current planned features into a camera twist, Pinocchio's Jacobian at the measured joint
state turns it into joint velocities, and MuJoCo's dynamics run for one camera period. The
true camera pose is logged for evaluation only; the loop never reads it.

Tracking (:class:`~vs_mujoco.servo.reference.Reference`): the planned features s_i* at
w_i = i / num_seg are followed in turn. The paper moves to the next when the largest error is
below 1 px; with feature noise that is rarely met mid-path, so intermediate segments are
passed at ``controller.segment_threshold_px``, and the final one (the measured desired view
itself) is converged when the largest error of the mean of the last
``controller.converge_frames`` errors is below ``controller.threshold_px``.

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
(the error grew past :func:`~vs_mujoco.servo.decision.divergence_bound_px`, or the error, the
interaction matrix, the Jacobian or the command was not finite: nothing non-finite is ever
sent); ``interrupted`` (SIGINT or SIGTERM); ``error`` (an unexpected exception inside a frame;
the message names it). A callback that fails (the video, the progress display) never ends
the run: it is dropped and named in the result's ``warnings``.

Each frame runs in phases (:func:`_frame`), on the run's fixed
:class:`~vs_mujoco.servo.loop_state.LoopContext`, the
:class:`~vs_mujoco.servo.loop_state.LoopState` carried between frames and the frame's own
:class:`~vs_mujoco.servo.loop_state.FrameState`; the law's decision is
:mod:`vs_mujoco.servo.decision`, the record's fields :mod:`vs_mujoco.servo.frame_record`.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from vs_mujoco.geometry.features import FeatureLayout, add_uniform_noise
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
from vs_mujoco.servo.decision import Command, control_frame, hold_frame
from vs_mujoco.servo.evaluation import ellipse_rows, largest_semi_axis_px, measured_margins
from vs_mujoco.servo.frame_record import record_arrays
from vs_mujoco.servo.loop_state import (
    Capture,
    FrameState,
    LoopContext,
    LoopState,
    Window,
    start_loop,
)
from vs_mujoco.servo.records import Status
from vs_mujoco.servo.reference import Reference
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.simulation import Simulation
from vs_mujoco.sim.windowed import RENDER_KINDS

__all__ = ["WINDOW_MARGIN_PX", "WINDOW_MOTION_FACTOR", "LoopResult", "close_frame",
           "finish_loop", "next_windows", "open_frame", "servo_loop"]

#: The search window of the next frame's extraction: the ellipses' boxes grown by this many px
#: plus WINDOW_MOTION_FACTOR times their largest motion over the last frame. A window too small
#: costs a second, whole-image search, never a different result (extraction.detect_targets).
WINDOW_MARGIN_PX = 12.0
WINDOW_MOTION_FACTOR = 3.0


def next_windows(previous: list[Detection] | None, current: list[Detection],
                 shape: tuple[int, ...], colors: Sequence[tuple[float, float, float]] | None
                 ) -> list[Window] | None:
    """The next frame's search windows (:func:`~vs_mujoco.perception.extraction.search_windows`;
    image px): the ``current`` ellipses' boxes grown by ``WINDOW_MARGIN_PX`` plus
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
        record: per-frame arrays (see :data:`~vs_mujoco.servo.frame_record.RECORD_FIELDS`).
        wall_time_s: wall time of the loop.
        stage_time_s: wall time per stage: render, extract, control (features, L, IBVS,
            Jacobian, joint command), physics, record (logging the frame), video (the
            on_frame callback); and evaluation: the ground truth and measured margins
            computed after the loop (not in the loop's wall time).
        largest_sphere_px: the largest semi-axis [px] of a sphere's extracted ellipse.
        warnings: the callbacks (on_frame, progress) that failed and were dropped, and why.
        renderer: the hand camera's OpenGL vendor, renderer and version strings
            (:meth:`~vs_mujoco.sim.simulation.Simulation.renderer_strings`).
    """

    status: Status
    message: str
    frame: int
    record: dict[str, np.ndarray]
    wall_time_s: float
    stage_time_s: dict[str, float] = field(default_factory=dict)
    largest_sphere_px: float = 0.0
    warnings: tuple[str, ...] = ()
    renderer: dict[str, str] = field(default_factory=dict)

    @property
    def frames(self) -> int:
        return len(self.record["t"])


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
        ref: the features to follow (:func:`~vs_mujoco.servo.reference.make_reference`).
        layout: the feature layout of the scene's targets (their order).
        noise_px: feature noise half-width (default: the scene's).
        on_frame: called each frame with (frame, image, detections, frame record) (video).
        progress: called with (segment, num_seg) each frame.
    """
    with signals.deferred():
        ctx, st = start_loop(sim, scene, kin, ref, layout, rng, noise_px, on_frame, progress)
        t_start = time.perf_counter()
        while _frame(ctx, st):
            pass
        return finish_loop(ctx, st, t_start)


def _frame(ctx: LoopContext, st: LoopState) -> bool:
    """One frame: render, extract, decide the command, record, show, then step the physics
    (or brake); False once the loop ends."""
    return close_frame(ctx, st, open_frame(ctx, st))


def open_frame(ctx: LoopContext, st: LoopState) -> FrameState:
    """A frame's first part: render, extract and decide the command (the frame's state:
    its image, detections, features, twist and joint command; ``st.status`` set when the
    run ends here)."""
    t0 = time.perf_counter()
    q = ctx.sim.q
    shot = ctx.sim.capture(st.search)  # the windows the extraction reads, or the full frame
    t1 = time.perf_counter()
    dets = detect_targets(shot.image, ctx.scene.targets, windows=st.search,
                          options=ctx.sim.extraction_options, full_image=shot.full)
    st.search = next_windows(st.prev_dets, dets, shot.image.shape, ctx.colors)
    st.prev_dets = dets
    t2 = time.perf_counter()
    fr = _new_frame(ctx, st, q, shot.image, dets)
    fr.render_kind, fr.rendered_px = shot.kind, shot.rendered_px
    _decide(ctx, st, fr)
    st.stage["render"] += t1 - t0 + shot.full_render_s  # the fallback's full frame: render
    st.stage["extract"] += t2 - t1 - shot.full_render_s
    st.stage["control"] += time.perf_counter() - t2
    return fr


def close_frame(ctx: LoopContext, st: LoopState, fr: FrameState) -> bool:
    """A frame's second part, after :func:`open_frame`: record it, show it, then step the
    physics under its command (or brake); False once the loop ends."""
    t3 = time.perf_counter()
    row, emax = _record(ctx, st, fr)
    _record_render(st, row, fr)
    t4 = time.perf_counter()
    _show(ctx, st, fr, row)
    st.stage["record"] += t4 - t3
    st.stage["video"] += time.perf_counter() - t4
    return _step(ctx, st, fr, emax)


def _record_render(st: LoopState, row: dict, fr: FrameState) -> None:
    """What the frame's render was (:data:`~vs_mujoco.sim.windowed.RENDER_KINDS`), into its
    row of the record."""
    row["render_kind"] = RENDER_KINDS.index(fr.render_kind)
    row["rendered_px"] = fr.rendered_px
    for k in ("render_kind", "rendered_px"):
        st.rows[k].append(row[k])


def _new_frame(ctx: LoopContext, st: LoopState, q: np.ndarray, img: np.ndarray,
               dets: list[Detection]) -> FrameState:
    """The frame's times (each command lasts a whole number of physics steps, to the next
    camera frame) and its desired features before any segment passing."""
    sim = ctx.sim
    n_steps = sim.steps_for(ctx.t_sim0 + (st.frame + 1) * ctx.period - sim.time)
    dt_next = n_steps * sim.timestep
    s_star, _, row_k = st.tracker.desired()
    return FrameState(
        q=q, img=img, dets=dets, now=sim.time - ctx.t_sim0, n_steps=n_steps, dt_next=dt_next,
        dt_prev=dt_next if st.t_prev_cmd is None else sim.time - st.t_prev_cmd,
        s_star=s_star, row_k=row_k, s=np.full(ctx.layout.size, np.nan))


def _decide(ctx: LoopContext, st: LoopState, fr: FrameState) -> None:
    """The frame's command: the law on the measurement that arrives now (or the held twist
    without one), the end of the run on a status, a signal or an exception; once ended, the
    brake."""
    running = st.status is None
    try:
        arrived = _deliver(ctx, st, fr)
        if arrived is None:  # nothing new: hold the previous twist (at start: none)
            fr.s = np.full(ctx.layout.size, np.nan)
            if st.status is None:
                _apply(st, fr, hold_frame(ctx, st, fr))
        else:
            _use(ctx, st, fr, arrived)
        if running:
            if st.status is None and (signum := signals.poll()) is not None:
                st.status = Status.INTERRUPTED
                st.message = (f"{signal.Signals(signum).name} at frame {st.frame} "
                              f"(t = {fr.now:.2f} s)")
                fr.qd = None
            if st.status is not None:
                st.end_frame = st.frame
            if fr.qd is None or st.status is not None:
                fr.twist = np.zeros(6)
    except Exception as e:  # a fault inside the frame: end the run, keep the record
        if st.status is None:
            st.status, st.end_frame = Status.ERROR, st.frame
            st.message = f"frame {st.frame}: {type(e).__name__}: {e}"
        fr.qd, fr.twist = None, np.zeros(6)
    fr.braking = st.status is not None
    if fr.braking:
        fr.qd = ctx.cmd.brake(fr.dt_prev)


def _deliver(ctx: LoopContext, st: LoopState, fr: FrameState) -> Capture | None:
    """The sensor: this frame's noisy features (when every target is detected) go into the
    inbox, unless the image is dropped; what arrives now is the capture of
    ``camera.latency_frames`` frames before (None: none)."""
    cam = ctx.scene.camera
    if all(d.ok for d in fr.dets):
        fr.s = add_uniform_noise(measured_features(fr.dets, ctx.layout, ctx.intr_est),
                                 ctx.layout, ctx.intr_est, ctx.noise_px, ctx.rng)
    dropped = ctx.drop_rng is not None and ctx.drop_rng.random() < cam.drop_probability
    st.inbox.append(None if dropped else (st.frame, fr.dets, fr.s))
    return st.inbox[0] if len(st.inbox) > cam.latency_frames else None


def _use(ctx: LoopContext, st: LoopState, fr: FrameState, arrived: Capture) -> None:
    """A measurement arrived: its error to the desired features (filtered first), and the
    law on it while the run goes on."""
    fr.capture, used, fr.s = arrived
    lost = [d for d in used if not d.ok]
    st.err = np.full(ctx.layout.size, np.nan)
    if not lost:
        if ctx.filt is not None:
            fr.s = ctx.filt(fr.s, fr.dt_prev)
        st.err = ctx.layout.pixel_error(fr.s, fr.s_star, ctx.intr_est)
    if st.status is None:
        command, st.err = control_frame(ctx, st, fr, lost, used)
        _apply(st, fr, command)
        st.held_twist = fr.twist
    fr.s_star, _, fr.row_k = st.tracker.desired()  # after any segment passing


def _apply(st: LoopState, fr: FrameState, command: Command) -> None:
    st.status, st.message = command.status, command.message
    fr.twist, fr.qd = command.twist, command.qd


def _record(ctx: LoopContext, st: LoopState, fr: FrameState) -> tuple[dict, float]:
    """The frame's row of the record (the true pose for evaluation only; the evaluation
    fields are computed from it and from the measured ellipses after the loop), and the
    largest error [px] (NaN: none)."""
    emax = float(np.max(np.abs(st.err))) if np.all(np.isfinite(st.err)) else float("nan")
    layout, intr_est = ctx.layout, ctx.intr_est
    row = {"t": fr.now, "q": fr.q, "qdot_cmd": fr.qd, "T_world_camera": ctx.sim.camera_pose(),
           "features_measured_px": layout.to_pixels(fr.s, intr_est),
           "features_desired_px": layout.to_pixels(fr.s_star, intr_est),
           "ellipses_px": ellipse_rows(fr.dets),
           "segment": fr.row_k, "reference_time": st.tracker.tau,
           "target_status": [STATUSES.index(d.status) for d in fr.dets],
           "error_px": emax,
           "twist": fr.twist, "joint_limit_margin": ctx.kin.limit_margin(fr.q),
           "command_scale": ctx.cmd.last_scale, "braking": fr.braking,
           "capture_frame": fr.capture}
    for k, v in row.items():
        st.rows[k].append(v)
    return row, emax


def _show(ctx: LoopContext, st: LoopState, fr: FrameState, row: dict) -> None:
    """The callbacks (video, progress). They are by-products: one that fails is named in the
    result's warnings and not called again, and the run goes on."""
    calls: list[tuple[str, Callable[..., None], tuple]] = []
    if ctx.on_frame is not None:
        calls.append(("on_frame", ctx.on_frame, (st.frame, fr.img, fr.dets, row)))
    if ctx.progress is not None:
        calls.append(("progress", ctx.progress, (fr.row_k, st.tracker.ref.num_seg)))
    for name, fn, args in calls:
        if name in st.failed_callbacks:
            continue
        try:
            fn(*args)
        except Exception as e:  # an output failed: drop it, never the run
            st.failed_callbacks.add(name)
            reason = (str(e).splitlines() or [""])[0]
            st.warnings.append(f"{name} callback failed at frame {st.frame} and was "
                               f"dropped: {type(e).__name__}: {reason}")


def _step(ctx: LoopContext, st: LoopState, fr: FrameState, emax: float) -> bool:
    """The physics for one camera period under the frame's command (the reference's time
    advanced first, unless braking); False once the arm is at rest after the end, the
    braking has lasted ``max_brake`` frames, or the physics failed."""
    if fr.braking and (not np.any(fr.qd) or st.frame - st.end_frame >= ctx.max_brake):
        return False
    if not fr.braking:
        st.tracker.advance(fr.dt_next, emax, _image_margin_px(ctx, fr))
    t5 = time.perf_counter()
    try:
        assert fr.qd is not None  # a command was decided, or the brake's
        ctx.sim.step(fr.qd, nstep=fr.n_steps)
    except Exception as e:  # the physics failed: nothing more can be commanded
        if st.status is None:
            st.status, st.end_frame = Status.ERROR, st.frame
        st.message += f"; physics failed at frame {st.frame}: {type(e).__name__}: {e}"
        return False
    st.t_prev_cmd = ctx.sim.time - fr.dt_next
    st.stage["physics"] += time.perf_counter() - t5
    st.frame += 1
    return True


def _image_margin_px(ctx: LoopContext, fr: FrameState) -> float:
    """The frame's measured image margin [px]: the smaller of the FOV margin and the sphere
    gap of its detections (NaN: none measured)."""
    vals = [v for v in measured_margins(fr.dets, ctx.intr_est,
                                        [t.kind for t in ctx.scene.targets]) if np.isfinite(v)]
    return min(vals) if vals else float("nan")


def finish_loop(ctx: LoopContext, st: LoopState, t_start: float) -> LoopResult:
    """Stop the arm, and the result: the record's arrays with the evaluation fields
    (``t_start``: the loop's start, :func:`time.perf_counter`)."""
    ctx.sim.stop()
    t_eval = time.perf_counter()
    record = record_arrays(st.rows, ctx.scene, ctx.layout, ctx.kin)
    spheres = [i for i, t in enumerate(ctx.scene.targets) if t.kind == "sphere"]
    largest_sphere = largest_semi_axis_px(
        record["ellipses_px"].reshape(-1, len(ctx.scene.targets), 5)[:, spheres])
    st.stage["evaluation"] = time.perf_counter() - t_eval
    message = st.message
    if record["qdot_cmd"].size and np.any(record["qdot_cmd"][-1]):
        message += "; the arm was stopped with the last recorded command not yet zero"
    assert st.status is not None  # the loop only ends with a status
    return LoopResult(st.status, message, st.end_frame, record, t_eval - t_start, st.stage,
                      largest_sphere, tuple(st.warnings), ctx.sim.renderer_strings())
