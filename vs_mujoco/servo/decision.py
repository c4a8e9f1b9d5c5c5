"""One frame's decision in the servo loop (:func:`vs_mujoco.servo.loop.servo_loop`): the checks
that end a run (a target lost, a diverging or non-finite error, convergence, the time limit)
and otherwise the IBVS twist and its joint command (:func:`control_frame`), or, on a frame
without a new image, the previous twist held (:func:`hold_frame`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vs_mujoco.exceptions import ControlError
from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.features import FeatureLayout
from vs_mujoco.geometry.projection import Projection
from vs_mujoco.geometry.targets import choose_interaction, interaction_with_planes, stacked_features
from vs_mujoco.perception.extraction import Detection
from vs_mujoco.servo.control import ibvs_twist
from vs_mujoco.servo.loop_state import FrameState, LoopContext, LoopState
from vs_mujoco.servo.records import Status

__all__ = ["DIVERGENCE_GROWTH", "Command", "control_frame", "divergence_bound_px", "hold_frame",
           "interaction_matrix"]

#: a run ends as ``diverged`` when its largest feature error [px] grows past this multiple of
#: its first frame's (unless that stays within the image diagonal)
DIVERGENCE_GROWTH = 2.0


def divergence_bound_px(width: int, height: int, err0_px: float) -> float:
    """The largest feature error [px] a run may reach before it ends as ``diverged``: the
    image diagonal of a ``width`` x ``height`` image [px], or :data:`DIVERGENCE_GROWTH` times
    the first frame's largest error ``err0_px`` [px] where that is larger. The first frame
    never passes it: divergence is an error that grew, not one that started large."""
    if not (width > 0 and height > 0 and np.isfinite(err0_px) and err0_px >= 0.0):
        raise ValueError(f"divergence bound of a {width} x {height} image with a first error "
                         f"of {err0_px} px: the size must be positive and the error finite")
    return max(float(np.hypot(width, height)), DIVERGENCE_GROWTH * err0_px)


@dataclass(frozen=True)
class Command:
    """What the law decides at one frame: a status that ends the run (None: it goes on) and
    its message, the camera twist (6,) and the joint command (7,) [rad/s] (None: none)."""

    status: Status | None
    message: str
    twist: np.ndarray
    qd: np.ndarray | None

    @classmethod
    def end(cls, status: Status, message: str) -> Command:
        """The run ends with ``status``: a zero twist, nothing commanded."""
        return cls(status, message, np.zeros(6), None)


def control_frame(ctx: LoopContext, st: LoopState, fr: FrameState, lost: list[Detection],
                  dets: list[Detection]) -> tuple[Command, np.ndarray]:
    """One frame of the law on the arrived measurement ``fr.s`` (its detections ``dets``,
    those of them ``lost``): the command, and the error (F,) [px] to the current desired
    features (after any segment passing)."""
    err, tracker, window = st.err, st.tracker, st.window
    if lost:
        return Command.end(Status.TARGET_LOST, f"frame {st.frame} (t = {fr.now:.2f} s): "
                           + ", ".join(f"target {d.name!r} {d.status}" for d in lost)), err
    if not np.all(np.isfinite(err)):
        return Command.end(Status.DIVERGED,
                           f"frame {st.frame}: the feature error is not finite"), err
    err = tracker.pass_segments(fr.s, err, ctx.layout, ctx.intr_est, window)
    if tracker.final:
        window.append(err.copy())
    emax = float(np.max(np.abs(err)))
    if st.err0_px is None:
        st.err0_px = emax
    bound = divergence_bound_px(ctx.intr_est.width, ctx.intr_est.height, st.err0_px)
    if emax > bound:
        return Command.end(Status.DIVERGED, f"frame {st.frame}: feature error {emax:.1f} px, "
                           f"past {bound:.1f} px (the image diagonal, or "
                           f"{DIVERGENCE_GROWTH:g} x the first frame's {st.err0_px:.1f} px)"), err
    if tracker.final and len(window) == window.maxlen and \
            np.max(np.abs(np.mean(window, axis=0))) < ctx.cfg.threshold_px:
        return Command.end(Status.CONVERGED, ""), err
    timeout = _time_limit(ctx, st, fr)
    return (timeout if timeout is not None else _law(ctx, st, fr, dets)), err


def _law(ctx: LoopContext, st: LoopState, fr: FrameState, dets: list[Detection]) -> Command:
    """The IBVS twist to the current desired features and its joint command."""
    cfg, tracker, cmd = ctx.cfg, st.tracker, ctx.cmd
    s_star, s_rate, k = tracker.desired()
    cmd.posture = tracker.posture()
    cmd.posture_rate = tracker.posture_rate()
    try:
        L = interaction_matrix(cfg.interaction, dets, tracker.ref.projections[k], ctx.layout,
                               ctx.intr_est)
        # the trajectory tracker's feedback is damped along poorly observable directions (the
        # final convergence too: the equilibrium is the plain law's); classical IBVS and the
        # paper's segments use the plain law of eq. (56)
        mu = cfg.ibvs_damping_px if tracker.timed else 0.0
        # the feed-forward is the planned camera twist itself, not one solved from ds*/dt
        # through the measured L^: where L^ is ill-conditioned along the path (two rings),
        # that solution is far larger than the planned twist
        ff = tracker.planned_twist()
        twist, _ = ibvs_twist(fr.s, s_star, L, cfg.gain, ctx.layout, ctx.intr_est,
                              s_rate if ff is None else None, tracker.rate, mu)
        if ff is not None:
            twist = twist + ff
        qd = cmd(ctx.kin.camera_jacobian(fr.q), twist, fr.q, fr.dt_next, fr.dt_prev)
    except ControlError as e:
        return Command.end(Status.DIVERGED, f"frame {st.frame}: {e}")
    return Command(None, "", twist, qd)


def _time_limit(ctx: LoopContext, st: LoopState, fr: FrameState) -> Command | None:
    """The end at ``controller.time_limit`` (when the next frame would pass it), or None."""
    if fr.now + 0.5 * fr.dt_next >= ctx.cfg.time_limit:
        return Command.end(Status.TIMEOUT, f"time limit {ctx.cfg.time_limit} s reached at "
                           f"frame {st.frame}")
    return None


def hold_frame(ctx: LoopContext, st: LoopState, fr: FrameState) -> Command:
    """A frame without a new image (latency, a dropped frame): the previous twist held,
    through the same joint command (its limits still apply)."""
    timeout = _time_limit(ctx, st, fr)
    if timeout is not None:
        return timeout
    try:
        return Command(None, "", st.held_twist,
                       ctx.cmd(ctx.kin.camera_jacobian(fr.q), st.held_twist, fr.q, fr.dt_next,
                               fr.dt_prev))
    except ControlError as e:
        return Command.end(Status.DIVERGED, f"frame {st.frame}: {e}")


def interaction_matrix(which: str, dets: list[Detection], ref_projs: list[Projection],
                       layout: FeatureLayout, intr: Intrinsics) -> np.ndarray:
    """L^ (F, 6) of the controller (``controller.interaction``): the measured ellipses
    (normalised with ``intr``) with the reference's planes, the reference's own L, or their
    mean."""
    return choose_interaction(
        which,
        lambda: interaction_with_planes([d.ellipse_px.to_normalised(intr) for d in dets
                                         if d.ellipse_px is not None], ref_projs, layout),
        lambda: stacked_features(ref_projs, layout)[1])
