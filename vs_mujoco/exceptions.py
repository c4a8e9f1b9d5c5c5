"""Exceptions of vs_mujoco: one root, one subclass per kind of failure.

Messages say what was expected, what was got, and where (file and field for scene errors).
"""

from __future__ import annotations

__all__ = ["ControlError", "DependencyError", "EstimationError", "InvalidArgumentError",
           "OutputError", "PlanInfeasibleError", "ProjectionError", "SceneError",
           "StorageError", "TargetNotVisibleError", "UnreachablePoseError", "VsMujocoError"]


class VsMujocoError(Exception):
    """Root of every error raised on purpose by vs_mujoco."""


class SceneError(VsMujocoError):
    """A scene file is invalid. The message names the file, the field and the fix."""

    def __init__(self, path: str, field: str, message: str):
        self.path = str(path)
        self.field = field
        self.detail = message
        super().__init__(f"{self.path}: [{field}] {message}")

    def __reduce__(self) -> tuple[type, tuple[object, ...]]:  # picklable (sweep workers)
        return (type(self), (self.path, self.field, self.detail))


class DependencyError(VsMujocoError):
    """A required package or system library is missing; the message says what to install."""


class UnreachablePoseError(VsMujocoError):
    """Inverse kinematics found no joint configuration inside the limits for a camera pose."""

    def __init__(self, message: str, position_residual_m: float, rotation_residual_rad: float):
        self.position_residual_m = float(position_residual_m)
        self.rotation_residual_rad = float(rotation_residual_rad)
        self.detail = message
        super().__init__(
            f"{message} (residual {position_residual_m * 1e3:.3f} mm, "
            f"{rotation_residual_rad:.2e} rad)"
        )

    def __reduce__(self) -> tuple[type, tuple[object, ...]]:  # picklable
        return (type(self), (self.detail, self.position_residual_m, self.rotation_residual_rad))


class ProjectionError(VsMujocoError):
    """A primitive has no elliptical image (behind the camera, camera inside the sphere, ...)."""


class TargetNotVisibleError(VsMujocoError):
    """A target needed by a stage is not usable in an image (lost, cut by the border, hidden)."""


class EstimationError(VsMujocoError):
    """Virtual visual servoing diverged, met a singular interaction matrix, or lacks a target."""


class PlanInfeasibleError(VsMujocoError):
    """No path satisfying every constraint was found."""


class OutputError(VsMujocoError):
    """An output folder may not be written (it holds files vs-mujoco did not write, it is the
    current folder, it is locked by another run, ...). The message says what to do."""


class StorageError(VsMujocoError):
    """A file could not be written because the machine's storage failed under it: the disk
    or quota is full (``ENOSPC``, ``EDQUOT``) or the device reports an I/O error (``EIO``).
    The message names the file and the free space left; the CLI exits 3.

    Attributes:
        path: the file that could not be written ("" if unknown).
    """

    def __init__(self, message: str, path: str = ""):
        self.path = str(path)
        super().__init__(message)

    def __reduce__(self) -> tuple[type, tuple[object, ...]]:  # picklable (sweep workers)
        return (type(self), (str(self), self.path))


class ControlError(VsMujocoError):
    """The controller met a non-finite or singular quantity (interaction matrix, Jacobian,
    twist) and sent nothing; the loop ends the run as ``diverged`` with this message."""


class InvalidArgumentError(VsMujocoError, ValueError):
    """A public function was called with an argument outside its domain (also a ValueError)."""
