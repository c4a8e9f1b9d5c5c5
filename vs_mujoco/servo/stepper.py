"""The servo loop one frame at a time, with the command chosen from outside.

:class:`ServoStepper` runs the frames of :func:`vs_mujoco.servo.loop.servo_loop` (the same
:func:`~vs_mujoco.servo.loop_state.start_loop`, :func:`~vs_mujoco.servo.loop.open_frame`,
:func:`~vs_mujoco.servo.loop.close_frame` and :func:`~vs_mujoco.servo.loop.finish_loop`), but
stops between a frame's decision and its physics: there the caller may replace the law's
camera twist (or send joint velocities), and the frame goes on with that command. Without a
replacement a run through the stepper is the loop's, frame for frame.

Each frame the loop's own law decides first (its checks end the run: a target lost, a
diverging or non-finite error, convergence, the time limit), and its twist is
:attr:`ServoStepper.law_twist`. A replacement twist goes through the same joint command
(:class:`~vs_mujoco.servo.control.JointCommand`: velocity, acceleration, jerk and position
limits, the null-space motion), from the command history as it was before the law's own call;
a non-finite one ends the run as ``diverged``. Joint velocities are clipped to the velocity
limits and to what keeps the joints inside their margins over the frame.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable

import numpy as np

from vs_mujoco.exceptions import ControlError, InvalidArgumentError
from vs_mujoco.geometry.features import FeatureLayout
from vs_mujoco.perception.extraction import Detection
from vs_mujoco.scene.settings import Scene
from vs_mujoco.servo.loop import LoopResult, close_frame, finish_loop, open_frame
from vs_mujoco.servo.loop_state import FrameState, start_loop
from vs_mujoco.servo.records import Status
from vs_mujoco.servo.reference import Reference
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.simulation import Simulation

__all__ = ["ServoStepper"]

#: the joint command's settings the law sets each frame (kept when its history is restored)
_LAW_SETTINGS = ("posture", "posture_rate")


class ServoStepper:
    """The servo loop from the simulation's current state, one frame per :meth:`step`.

    After construction frame 0 is rendered, extracted and decided (:attr:`frame`); each
    :meth:`step` sends that frame's command (the law's, or the one given), steps the physics
    and decides the next frame. Once a status is decided the arm brakes to rest within its
    limits (those frames rendered and recorded, in the same :meth:`step`) and :attr:`result`
    is the loop's :class:`~vs_mujoco.servo.loop.LoopResult`.

    Args: those of :func:`~vs_mujoco.servo.loop.servo_loop`.
    """

    def __init__(self, sim: Simulation, scene: Scene, kin: Kinematics, ref: Reference,
                 layout: FeatureLayout, rng: np.random.Generator, *,
                 noise_px: float | None = None,
                 on_frame: Callable[[int, np.ndarray, list[Detection], dict], None] | None = None,
                 progress: Callable[[int, int], None] | None = None):
        self.ctx, self.state = start_loop(sim, scene, kin, ref, layout, rng, noise_px,
                                          on_frame, progress)
        self._t_start = time.perf_counter()
        self.result: LoopResult | None = None
        self._open()

    def _open(self) -> None:
        """Decide the next frame, the joint command's history kept as it was before."""
        self._history = copy.copy(self.ctx.cmd)
        self.frame: FrameState = open_frame(self.ctx, self.state)

    @property
    def running(self) -> bool:
        """No status decided yet: the current frame's command may be replaced."""
        return self.state.status is None

    @property
    def law_twist(self) -> np.ndarray:
        """The current frame's camera twist (6,) [m/s, rad/s] from the loop's own law (camera
        frame, OpenCV axes; zero once the run has ended), a copy."""
        return np.array(self.frame.twist, dtype=float)

    def step(self, twist: np.ndarray | None = None,
             joint_velocities: np.ndarray | None = None) -> bool:
        """Send the current frame's command -- ``twist`` (6,) [m/s, rad/s] in the camera
        frame, or ``joint_velocities`` (7,) [rad/s], or the law's with neither -- step the
        physics and decide the next frame; False once the run has ended (then braked to rest,
        :attr:`result` set).

        Raises:
            InvalidArgumentError: both given, a wrong shape, or the run has already ended.
        """
        if self.result is not None:
            raise InvalidArgumentError("the run has ended; start a new one")
        if twist is not None and joint_velocities is not None:
            raise InvalidArgumentError("give a twist or joint velocities, not both")
        if self.running and (twist is not None or joint_velocities is not None):
            self._replace(twist, joint_velocities)
        while close_frame(self.ctx, self.state, self.frame):
            self._open()
            if self.running:
                return True
        self.result = finish_loop(self.ctx, self.state, self._t_start)
        return False

    def _replace(self, twist: np.ndarray | None, qd: np.ndarray | None) -> None:
        """The current frame's command from ``twist`` (6,) or ``qd`` (7,) instead of the
        law's, the joint command's history first restored to before the law's call."""
        ctx, st, fr = self.ctx, self.state, self.frame
        value = np.asarray(twist if twist is not None else qd, dtype=float)
        if value.shape != ((6,) if twist is not None else (7,)):
            raise InvalidArgumentError(f"a {'twist' if twist is not None else 'joint velocity'}"
                                       f" command has shape {(6,) if twist is not None else (7,)}"
                                       f", got {value.shape}")
        cmd = ctx.cmd
        vars(cmd).update({k: v for k, v in vars(self._history).items()
                          if k not in _LAW_SETTINGS})
        try:
            if twist is not None:
                fr.qd = cmd(ctx.kin.camera_jacobian(fr.q), value, fr.q, fr.dt_next, fr.dt_prev)
                fr.twist = value.copy()
            else:
                fr.qd = self._joint_command(value)
                fr.twist = np.zeros(6)
        except ControlError as e:
            st.status, st.end_frame = Status.DIVERGED, st.frame
            st.message = f"frame {st.frame}: {e}"
            fr.twist, fr.braking = np.zeros(6), True
            fr.qd = cmd.brake(fr.dt_prev)
        st.held_twist = fr.twist

    def _joint_command(self, qd: np.ndarray) -> np.ndarray:
        """``qd`` (7,) [rad/s] clipped to the velocity limits and to what keeps every joint
        inside its margin after the frame (one that is past it may stand still); the joint
        command's history set to it (so that a brake starts from it).

        Raises:
            ControlError: ``qd`` is not finite.
        """
        if not np.all(np.isfinite(qd)):
            raise ControlError("non-finite joint velocities; nothing was commanded")
        cmd, fr = self.ctx.cmd, self.frame
        lo = np.minimum((cmd.q_lower + cmd.limit_margin - fr.q) / fr.dt_next, 0.0)
        hi = np.maximum((cmd.q_upper - cmd.limit_margin - fr.q) / fr.dt_next, 0.0)
        out = np.clip(np.clip(qd, -cmd.v_max, cmd.v_max), lo, hi)
        cmd.reset(out)
        return out
