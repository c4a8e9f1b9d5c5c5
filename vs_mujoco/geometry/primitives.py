"""The scene's primitives, in the world frame (metres): circle and sphere targets, obstacles.

Plain frozen records; :mod:`vs_mujoco.scene.loader` builds them from a scene file and validates
them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Circle", "Obstacle", "Sphere", "Target"]


@dataclass(frozen=True)
class Circle:
    """A planar circle target (world frame), drawn as a flat ring whose *outer* edge is the
    circle. ``normal`` is unit; ``radius`` and ring ``width`` in metres (width = radius draws a
    full disc)."""

    name: str
    center: np.ndarray  # (3,) m
    normal: np.ndarray  # (3,) unit
    radius: float  # m
    color: tuple[float, float, float]
    width: float = 0.0  # m
    kind: str = "circle"


@dataclass(frozen=True)
class Sphere:
    """A sphere target (world frame), radius in metres."""

    name: str
    center: np.ndarray  # (3,) m
    radius: float  # m
    color: tuple[float, float, float]
    kind: str = "sphere"


Target = Circle | Sphere


@dataclass(frozen=True)
class Obstacle:
    """A point obstacle (the paper's l_obs) the camera keeps ``safe_distance`` (m) away from.

    ``radius`` (m) is only the drawn size.
    """

    center: np.ndarray
    safe_distance: float
    radius: float
