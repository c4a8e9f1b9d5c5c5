"""An arm's URDF files and its kinematics in Pinocchio (camera frame included).

The URDF and meshes are read from the installed ``example-robot-data`` package; nothing of it is
copied into this repository. Which arm, which joints and which flange come from its
:class:`~vs_mujoco.scene.robots.RobotDescription`. :class:`Kinematics` owns the Pinocchio model
and data (the description's locked joints held at zero) with an operational frame ``camera``
(OpenCV axes) placed on the flange by the hand-eye transform.
"""

from __future__ import annotations

import importlib.metadata
import math
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from vs_mujoco.exceptions import DependencyError, UnreachablePoseError
from vs_mujoco.scene.robots import DEFAULT_ROBOT, RobotDescription

__all__ = ["CAMERA_FRAME", "REACH_SLACK_M", "Kinematics", "RobotFiles", "find_robot_files",
           "urdf_joint_limits", "urdf_text"]

CAMERA_FRAME = "camera"


@dataclass(frozen=True)
class RobotFiles:
    """Locations inside the installed example-robot-data package."""

    urdf: Path  # .../share/example-robot-data/<description.urdf>
    share: Path  # .../share/example-robot-data (what package://example-robot-data/ names)


@lru_cache(maxsize=8)
def find_robot_files(robot: RobotDescription = DEFAULT_ROBOT) -> RobotFiles:
    """Find the arm's URDF shipped by the installed ``example-robot-data`` distribution.

    Raises:
        DependencyError: the package is not installed or does not ship the arm.
    """
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise DependencyError(
            f"the Python package 'example-robot-data' is not installed; it provides the "
            f"{robot.title} URDF. Install it with: pip install example-robot-data") from None
    suffix = robot.urdf
    for f in dist.files or ():
        if str(f).replace("\\", "/").endswith(suffix):
            urdf = Path(str(dist.locate_file(f))).resolve()
            if urdf.is_file():
                return RobotFiles(urdf=urdf, share=urdf.parents[len(Path(suffix).parts) - 1])
    raise DependencyError(
        f"example-robot-data {dist.version} is installed but does not contain {suffix}; "
        "reinstall it with: pip install --force-reinstall example-robot-data")


def urdf_text(robot: RobotDescription = DEFAULT_ROBOT) -> str:
    """The arm's URDF with ``package://example-robot-data/`` resolved to absolute paths."""
    files = find_robot_files(robot)
    return files.urdf.read_text().replace("package://example-robot-data/", f"{files.share}/")


@lru_cache(maxsize=8)
def urdf_joint_limits(robot: RobotDescription = DEFAULT_ROBOT) -> dict[str, dict[str, float]]:
    """Per arm joint, the URDF's ``<limit>``: lower, upper [rad], velocity [rad/s], effort
    [N m] (read once; the same values Pinocchio loads)."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(urdf_text(robot))
    out = {}
    for j in root.iter("joint"):
        name = j.get("name")
        lim = j.find("limit")
        if name in robot.arm_joints and lim is not None:
            out[name] = {k: float(lim.get(k, "nan"))
                         for k in ("lower", "upper", "velocity", "effort")}
    missing = [n for n in robot.arm_joints if n not in out]
    if missing:
        raise DependencyError(f"the {robot.title} URDF has no <limit> for {missing}")
    return out


#: added to :meth:`Kinematics.camera_reach_m` where a pose is refused for its distance alone
#: (the numerical maximum could miss a slightly farther configuration)
REACH_SLACK_M = 0.03
#: Kinematics._reach per (robot, point, hand-eye pose (T_hand_camera's bytes))
_REACH: dict[tuple[str, str, bytes], float] = {}


def _norm(v: np.ndarray) -> float:
    """The Euclidean norm of a 1-D float array, as ``np.linalg.norm`` computes it
    (``sqrt(v . v)``), without its dispatch."""
    return math.sqrt(float(v.dot(v)))


class Kinematics:
    """Pinocchio model of an n-joint arm (its locked joints held at zero) with a ``camera``
    frame on its flange and a ``wrist`` frame at its last joint's origin.

    Args:
        T_hand_camera: camera pose in the flange frame (the description's ``flange``), OpenCV
            axes, shape (4, 4).
        robot: the arm (default: the Panda).

    Attributes:
        robot: the description.
        model, data: Pinocchio model and data (nq = nv = n, order of ``robot.arm_joints``).
        q_lower, q_upper: joint position limits [rad] (n,), from the URDF.
        v_max: joint velocity limits [rad/s] (n,), from the URDF.
        a_max, j_max: joint acceleration [rad/s^2] and jerk [rad/s^3] limits (n,), from the
            description.
    """

    def __init__(self, T_hand_camera: np.ndarray, robot: RobotDescription = DEFAULT_ROBOT):
        import pinocchio as pin

        self._pin = pin
        self.robot = robot
        full = pin.buildModelFromXML(urdf_text(robot))
        lock = [full.getJointId(n) for n in robot.locked_joints]
        reduced = (pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full)
        names = [reduced.names[i] for i in range(1, reduced.njoints)]
        if tuple(names) != robot.arm_joints:
            raise DependencyError(f"unexpected {robot.title} joints in the URDF: {names}, "
                                  f"expected {list(robot.arm_joints)}")
        if not reduced.existFrame(robot.flange):
            raise DependencyError(f"the {robot.title} URDF has no flange link {robot.flange!r}")
        hand = reduced.getFrameId(robot.flange)
        fr = reduced.frames[hand]
        placement = fr.placement * pin.SE3(np.asarray(T_hand_camera, dtype=float))
        self.camera_frame_id = reduced.addFrame(
            pin.Frame(CAMERA_FRAME, fr.parentJoint, hand, placement, pin.FrameType.OP_FRAME))
        last = reduced.njoints - 1
        self.wrist_frame_id = reduced.addFrame(
            pin.Frame("wrist", last, reduced.getFrameId(names[-1]), pin.SE3.Identity(),
                      pin.FrameType.OP_FRAME))
        self.model = reduced
        self.data = reduced.createData()
        self.nq = len(names)
        self.q_lower = reduced.lowerPositionLimit.copy()
        self.q_upper = reduced.upperPositionLimit.copy()
        self.v_max = reduced.velocityLimit.copy()
        self.a_max = np.array(robot.acceleration_limits, dtype=float)
        self.j_max = np.array(robot.jerk_limits, dtype=float)
        self.T_hand_camera = np.array(T_hand_camera, dtype=float)

    def camera_pose(self, q: np.ndarray) -> np.ndarray:
        """T_world_camera (4, 4), OpenCV camera axes, at joint angles q (n,) [rad]."""
        pin = self._pin
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return self.data.oMf[self.camera_frame_id].homogeneous.copy()

    def camera_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Camera Jacobian (6, n): qdot [rad/s] -> camera twist [v, omega] in the camera frame."""
        pin = self._pin
        return pin.computeFrameJacobian(self.model, self.data, np.asarray(q, dtype=float),
                                        self.camera_frame_id, pin.ReferenceFrame.LOCAL)

    def jacobian_smin(self, q: np.ndarray) -> float:
        """Smallest singular value of the camera Jacobian at q: the arm's distance to a
        singular configuration (the controller damps below control.SINGULAR_REGION)."""
        return float(np.linalg.svd(self.camera_jacobian(q), compute_uv=False)[-1])

    def shoulder(self) -> np.ndarray:
        """The first joint's origin in the world (3,) [m]: fixed whatever q (the centre the
        camera's reach is measured from)."""
        return np.array(self.model.jointPlacements[1].translation, dtype=float)

    def camera_reach_m(self) -> float:
        """The camera's largest distance [m] from :meth:`shoulder` over the joint ranges,
        found numerically (:meth:`_reach`), well inside the triangle inequality over the
        links. A numerical maximum, not a bound: callers add a margin
        (:data:`REACH_SLACK_M`)."""
        return self._reach("camera", self.camera_frame_id)

    def wrist_in_camera(self) -> np.ndarray:
        """The wrist point (3,) [m] in the camera frame: the last joint's origin, on its axis,
        so the same for every q (the last joint turns the camera about it)."""
        pin = self._pin
        q = 0.5 * (self.q_lower + self.q_upper)
        pin.framesForwardKinematics(self.model, self.data, q)
        T_c = self.data.oMf[self.camera_frame_id]
        return np.array(T_c.actInv(self.data.oMf[self.wrist_frame_id].translation))

    def wrist_reach_m(self) -> float:
        """The wrist point's largest distance [m] from :meth:`shoulder` over the joint ranges
        (:meth:`_reach`): a camera pose whose wrist point (:meth:`wrist_in_camera`)
        lies farther is out of reach whatever its last joint's angle. A numerical maximum: callers
        add :data:`REACH_SLACK_M`."""
        return self._reach("wrist", self.wrist_frame_id)

    def _reach(self, what: str, frame_id: int) -> float:
        """A frame's largest distance [m] from :meth:`shoulder` over the joint ranges: the
        farthest of 2000 seeded random configurations, each of the 5 farthest refined by
        bounded local maximisation (L-BFGS-B). Cached per (robot, frame, hand-eye pose) for the
        process."""
        key = (self.robot.name, what, self.T_hand_camera.tobytes())
        if key in _REACH:
            return _REACH[key]
        from scipy.optimize import minimize

        pin, c = self._pin, self.shoulder()

        def dist(q: np.ndarray) -> float:
            pin.framesForwardKinematics(self.model, self.data, q)
            return float(np.linalg.norm(self.data.oMf[frame_id].translation - c))

        rng = np.random.default_rng(0x5EAC)
        qs = rng.uniform(self.q_lower, self.q_upper, (2000, self.nq))
        d = np.array([dist(q) for q in qs])
        best = float(d.max())
        for q0 in qs[np.argsort(-d)[:5]]:
            r = minimize(lambda q: -dist(q), q0, method="L-BFGS-B",
                         bounds=list(zip(self.q_lower, self.q_upper, strict=True)))
            best = max(best, -float(r.fun))
        _REACH[key] = best
        return best

    def limit_margin(self, q: np.ndarray) -> float:
        """Smallest distance [rad] of q to a joint position limit (negative if outside)."""
        q = np.asarray(q, dtype=float)
        return float(np.min(np.minimum(q - self.q_lower, self.q_upper - q)))

    def branch_seeds(self, q_prev: np.ndarray, w: float, q_initial: np.ndarray,
                     q_desired: np.ndarray) -> tuple[np.ndarray, ...]:
        """IK seeds (n,) at path abscissa w, in order: the joint-space interpolation from the
        initial to the desired configuration at w (the arm took both views, so that homotopy
        ends on a branch that reaches the path's end; a chain that only continues the
        previous solution can ride a joint into its limit on large rolls and jump to another
        branch the arm cannot reach in its null space), the previous solution, the desired
        configuration, the initial one, the middle of the joint ranges."""
        q0 = np.asarray(q_initial, dtype=float)
        q1 = np.asarray(q_desired, dtype=float)
        return (q0 + w * (q1 - q0), np.asarray(q_prev, dtype=float), q1, q0,
                0.5 * (self.q_lower + self.q_upper))

    def solve_ik_branch(self, T_world_camera: np.ndarray, seeds: Iterable[np.ndarray], *,
                        limit_margin: float,
                        smin_min: float) -> tuple[np.ndarray, float, str]:
        """IK from each seed in turn (:meth:`solve_ik`), keeping the first solution whose
        camera Jacobian's smallest singular value is at least ``smin_min`` (away from
        singular configurations); if none is, the solution with the largest one. Returns
        (q (n,), its smallest singular value, "" or why the last seed failed).

        Raises:
            UnreachablePoseError: no seed reaches the pose within the limits.
        """
        best: tuple[np.ndarray, float] | None = None
        why, last_error = "", None
        for seed in seeds:
            try:
                q = self.solve_ik(T_world_camera, seed, limit_margin=limit_margin)
            except UnreachablePoseError as e:
                why, last_error = str(e), e
                continue
            s = self.jacobian_smin(q)
            if s >= smin_min:
                return q, s, ""
            why = (f"near a singular configuration (smallest singular value of the camera "
                   f"Jacobian {s:.3f} < {smin_min})")
            if best is None or s > best[1]:
                best = (q, s)
        if best is None:
            assert last_error is not None
            raise last_error
        return best[0], best[1], why

    def follow_poses(self, T_world_cameras: np.ndarray, q0: np.ndarray, *,
                     limit_margin: float = 0.02, max_step_rad: float = 0.3
                     ) -> tuple[np.ndarray, int | None, str]:
        """The arm's joint path along camera poses by continuation: IK at each pose in turn,
        seeded by the previous solution (:meth:`solve_ik`'s minimum-norm steps stay on its
        branch), ``limit_margin`` [rad] inside the limits. It stops at the first pose that is
        reached only beyond the limits or by a jump of more than ``max_step_rad`` in a joint
        (another branch, which the arm cannot move to while the camera stays on the poses).

        Args:
            T_world_cameras: (N, 4, 4) camera poses in the world, to follow from ``q0``.
            q0: (n,) the arm's joints [rad] at the pose before the first.
        Returns:
            (qs (k + 1, n): q0 and the configurations of the poses followed; None or the
            index of the pose where it stopped; "" or why).
        """
        q = np.asarray(q0, dtype=float).copy()
        qs = [q]
        for i, T in enumerate(np.asarray(T_world_cameras, dtype=float)):
            try:
                qn = self.solve_ik(T, q, limit_margin=limit_margin)
            except UnreachablePoseError as e:
                return np.array(qs), i, str(e)
            step = np.abs(qn - q)
            if step.max() > max_step_rad:
                j = int(np.argmax(step))
                return np.array(qs), i, (f"reached only by a jump of {step[j]:.2f} rad in "
                                         f"joint {j + 1} (another branch)")
            q = qn
            qs.append(q)
        return np.array(qs), None, ""

    def solve_ik(self, T_world_camera: np.ndarray, q_seed: np.ndarray, *,
                 limit_margin: float = 0.05, tol_m: float = 1e-5,
                 tol_rad: float = 1e-5) -> np.ndarray:
        """Joint angles placing the camera at ``T_world_camera``, inside the limits.

        Gauss-Newton on the SE(3) log error (minimum-norm steps, so the solution stays near
        ``q_seed`` and on its branch), clipped to ``limit_margin`` rad inside every limit; if
        that stalls (a limit active), bounded nonlinear least squares (scipy, trf) from there.

        Raises:
            UnreachablePoseError: the best solution misses the pose by more than the tolerances.
        """
        from scipy.optimize import least_squares

        pin = self._pin
        target = pin.SE3(np.asarray(T_world_camera, dtype=float))
        target_inv = target.inverse()
        lo = self.q_lower + limit_margin
        hi = self.q_upper - limit_margin
        x0 = np.clip(np.asarray(q_seed, dtype=float), lo, hi)

        def residual(q: np.ndarray) -> np.ndarray:
            pin.framesForwardKinematics(self.model, self.data, q)
            return pin.log6(target_inv * self.data.oMf[self.camera_frame_id]).vector

        def jac(q: np.ndarray) -> np.ndarray:
            pin.framesForwardKinematics(self.model, self.data, q)
            err = target_inv * self.data.oMf[self.camera_frame_id]
            J = pin.computeFrameJacobian(self.model, self.data, q, self.camera_frame_id,
                                         pin.ReferenceFrame.LOCAL)
            return pin.Jlog6(err) @ J

        q = x0.copy()
        r = residual(q)
        for _ in range(50):
            if _norm(r[:3]) < 0.1 * tol_m and _norm(r[3:]) < 0.1 * tol_rad:
                return q
            q_new = np.clip(q - np.linalg.lstsq(jac(q), r, rcond=None)[0], lo, hi)
            r_new = residual(q_new)
            if _norm(r_new) >= _norm(r):
                break  # stalled (a limit is active): hand over to the bounded solver
            q, r = q_new, r_new
        x0 = q
        sol = least_squares(residual, x0, jac=jac, bounds=(lo, hi), method="trf",
                            xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=500)
        r = residual(sol.x)
        dp, dr = float(np.linalg.norm(r[:3])), float(np.linalg.norm(r[3:]))
        if dp > tol_m or dr > tol_rad:
            raise UnreachablePoseError(
                f"no joint configuration within the {self.robot.title}'s limits (margin "
                f"{limit_margin} rad) reaches the camera pose", dp, dr)
        return sol.x
