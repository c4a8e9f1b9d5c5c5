"""The Panda: where its URDF lives, and its kinematics in Pinocchio (camera frame included).

The URDF and meshes are read from the installed ``example-robot-data`` package; nothing of it is
copied into this repository. :class:`Kinematics` owns the Pinocchio model and data (fingers
locked) with an operational frame ``camera`` (OpenCV axes) placed by the hand-eye transform.
"""

from __future__ import annotations

import importlib.metadata
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from vs_mujoco.exceptions import DependencyError, UnreachablePoseError

__all__ = ["ARM_JOINTS", "CAMERA_FRAME", "FINGER_JOINTS", "HAND_FRAME",
           "PANDA_ACCELERATION_LIMITS", "PANDA_JERK_LIMITS", "REACH_SLACK_M", "Kinematics",
           "RobotFiles", "find_panda_files", "urdf_joint_limits", "urdf_text"]

ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
HAND_FRAME = "panda_hand"
CAMERA_FRAME = "camera"
#: the wrist point: its origin lies on joint 7's axis (Kinematics.wrist_in_camera)
WRIST_FRAME = "panda_link7"
_URDF_SUFFIX = "robots/panda_description/urdf/panda.urdf"

#: Franka's published joint limits (Franka Control Interface documentation, Panda):
#: acceleration [rad/s^2] and jerk [rad/s^3] per joint. Position and velocity limits come
#: from the URDF.
PANDA_ACCELERATION_LIMITS = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
PANDA_JERK_LIMITS = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])


@dataclass(frozen=True)
class RobotFiles:
    """Locations inside the installed example-robot-data package."""

    urdf: Path  # .../share/example-robot-data/robots/panda_description/urdf/panda.urdf
    share: Path  # .../share/example-robot-data (what package://example-robot-data/ names)


@lru_cache(maxsize=1)
def find_panda_files() -> RobotFiles:
    """Find the Panda URDF shipped by the installed ``example-robot-data`` distribution.

    Raises:
        DependencyError: the package is not installed or does not ship the Panda.
    """
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise DependencyError(
            "the Python package 'example-robot-data' is not installed; it provides the Panda "
            "URDF. Install it with: pip install example-robot-data") from None
    for f in dist.files or ():
        if str(f).replace("\\", "/").endswith(_URDF_SUFFIX):
            urdf = Path(str(dist.locate_file(f))).resolve()
            if urdf.is_file():
                return RobotFiles(urdf=urdf, share=urdf.parents[3])
    raise DependencyError(
        f"example-robot-data {dist.version} is installed but does not contain {_URDF_SUFFIX}; "
        "reinstall it with: pip install --force-reinstall example-robot-data")


def urdf_text() -> str:
    """The Panda URDF with ``package://example-robot-data/`` resolved to absolute paths."""
    files = find_panda_files()
    return files.urdf.read_text().replace("package://example-robot-data/", f"{files.share}/")


@lru_cache(maxsize=1)
def urdf_joint_limits() -> dict[str, dict[str, float]]:
    """Per arm joint, the URDF's ``<limit>``: lower, upper [rad], velocity [rad/s], effort
    [N m] (read once; the same values Pinocchio loads)."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(urdf_text())
    out = {}
    for j in root.iter("joint"):
        name = j.get("name")
        lim = j.find("limit")
        if name in ARM_JOINTS and lim is not None:
            out[name] = {k: float(lim.get(k, "nan"))
                         for k in ("lower", "upper", "velocity", "effort")}
    missing = [n for n in ARM_JOINTS if n not in out]
    if missing:
        raise DependencyError(f"the Panda URDF has no <limit> for {missing}")
    return out


#: added to :meth:`Kinematics.camera_reach_m` where a pose is refused for its distance alone
#: (the numerical maximum could miss a slightly farther configuration)
REACH_SLACK_M = 0.03
#: Kinematics._reach per (point, hand-eye pose (T_hand_camera's bytes))
_REACH: dict[tuple[str, bytes], float] = {}


class Kinematics:
    """Pinocchio model of the 7-joint arm (fingers locked closed) with a ``camera`` frame.

    Args:
        T_hand_camera: camera pose in ``panda_hand``, OpenCV axes, shape (4, 4).

    Attributes:
        model, data: Pinocchio model and data (nq = nv = 7, order of ``ARM_JOINTS``).
        q_lower, q_upper: joint position limits [rad] (7,), from the URDF.
        v_max: joint velocity limits [rad/s] (7,), from the URDF.
    """

    def __init__(self, T_hand_camera: np.ndarray):
        import pinocchio as pin

        self._pin = pin
        full = pin.buildModelFromXML(urdf_text())
        lock = [full.getJointId(n) for n in FINGER_JOINTS]
        reduced = pin.buildReducedModel(full, lock, pin.neutral(full))
        hand = reduced.getFrameId(HAND_FRAME)
        fr = reduced.frames[hand]
        placement = fr.placement * pin.SE3(np.asarray(T_hand_camera, dtype=float))
        self.camera_frame_id = reduced.addFrame(
            pin.Frame(CAMERA_FRAME, fr.parentJoint, hand, placement, pin.FrameType.OP_FRAME))
        self.model = reduced
        self.data = reduced.createData()
        names = [reduced.names[i] for i in range(1, reduced.njoints)]
        if tuple(names) != ARM_JOINTS:
            raise DependencyError(f"unexpected Panda joints in the URDF: {names}")
        self.q_lower = reduced.lowerPositionLimit.copy()
        self.q_upper = reduced.upperPositionLimit.copy()
        self.v_max = reduced.velocityLimit.copy()
        self.T_hand_camera = np.array(T_hand_camera, dtype=float)

    def camera_pose(self, q: np.ndarray) -> np.ndarray:
        """T_world_camera (4, 4), OpenCV camera axes, at joint angles q (7,) [rad]."""
        pin = self._pin
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return self.data.oMf[self.camera_frame_id].homogeneous.copy()

    def camera_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Camera Jacobian (6, 7): qdot [rad/s] -> camera twist [v, omega] in the camera frame."""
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
        """The wrist point (3,) [m] in the camera frame: the origin of ``panda_link7``, on
        joint 7's axis, so the same for every q (joint 7 turns the camera about it)."""
        pin = self._pin
        q = 0.5 * (self.q_lower + self.q_upper)
        pin.framesForwardKinematics(self.model, self.data, q)
        T_c = self.data.oMf[self.camera_frame_id]
        return np.array(T_c.actInv(self.data.oMf[self._wrist_frame()].translation))

    def wrist_reach_m(self) -> float:
        """The wrist point's largest distance [m] from :meth:`shoulder` over the joint ranges
        (:meth:`_reach`): a camera pose whose wrist point (:meth:`wrist_in_camera`)
        lies farther is out of reach whatever its joint 7 angle. A numerical maximum: callers
        add :data:`REACH_SLACK_M`."""
        return self._reach("wrist", self._wrist_frame())

    def _wrist_frame(self) -> int:
        return self.model.getFrameId(WRIST_FRAME)

    def _reach(self, what: str, frame_id: int) -> float:
        """A frame's largest distance [m] from :meth:`shoulder` over the joint ranges: the
        farthest of 2000 seeded random configurations, each of the 5 farthest refined by
        bounded local maximisation (L-BFGS-B). Cached per (frame, hand-eye pose) for the
        process."""
        key = (what, self.T_hand_camera.tobytes())
        if key in _REACH:
            return _REACH[key]
        from scipy.optimize import minimize

        pin, c = self._pin, self.shoulder()

        def dist(q: np.ndarray) -> float:
            pin.framesForwardKinematics(self.model, self.data, q)
            return float(np.linalg.norm(self.data.oMf[frame_id].translation - c))

        rng = np.random.default_rng(0x5EAC)
        qs = rng.uniform(self.q_lower, self.q_upper, (2000, 7))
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
        """IK seeds (7,) at path abscissa w, in order: the joint-space interpolation from the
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
        (q (7,), its smallest singular value, "" or why the last seed failed).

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
            q0: (7,) the arm's joints [rad] at the pose before the first.
        Returns:
            (qs (k + 1, 7): q0 and the configurations of the poses followed; None or the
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
        for _ in range(50):
            r = residual(q)
            if np.linalg.norm(r[:3]) < 0.1 * tol_m and np.linalg.norm(r[3:]) < 0.1 * tol_rad:
                return q
            q_new = np.clip(q - np.linalg.lstsq(jac(q), r, rcond=None)[0], lo, hi)
            if np.linalg.norm(residual(q_new)) >= np.linalg.norm(r):
                break  # stalled (a limit is active): hand over to the bounded solver
            q = q_new
        x0 = q
        sol = least_squares(residual, x0, jac=jac, bounds=(lo, hi), method="trf",
                            xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=500)
        r = residual(sol.x)
        dp, dr = float(np.linalg.norm(r[:3])), float(np.linalg.norm(r[3:]))
        if dp > tol_m or dr > tol_rad:
            raise UnreachablePoseError(
                f"no joint configuration within the Panda's limits (margin {limit_margin} rad) "
                "reaches the camera pose", dp, dr)
        return sol.x
