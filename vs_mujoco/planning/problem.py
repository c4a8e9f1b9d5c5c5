"""The planning problem: the model and obstacles in F0, the estimated intrinsics, the planner
settings, and the constraints they give.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.primitives import Obstacle, Target
from vs_mujoco.planning.constraint import Constraint, pairs
from vs_mujoco.planning.depth import Depth
from vs_mujoco.planning.fov import FieldOfView
from vs_mujoco.planning.obstacle import ObstacleClearance
from vs_mujoco.planning.occlusion import Eq47Separation, SphereOcclusion
from vs_mujoco.planning.reach import ArmReach, Reach
from vs_mujoco.planning.separation import CircleSeparation
from vs_mujoco.scene.settings import FeatureConfig, PlannerConfig

__all__ = ["Problem"]


@dataclass(frozen=True)
class Problem:
    """What the planner needs: model and obstacles in F0, the estimated intrinsics, settings."""

    model: tuple[Target, ...]
    obstacles: tuple[Obstacle, ...]
    intr: Intrinsics
    config: PlannerConfig
    #: the features the plan's s_i* are given in (the constraints are geometric: they do not
    #: depend on it)
    features: FeatureConfig = FeatureConfig()
    #: the arm's reach (None: no arm constraint)
    reach: Reach | None = None

    def box(self) -> tuple[float, float, float, float]:
        """Normalised image box shrunk by the margin: (left, right, top, bottom)."""
        return self.intr.image_box_normalised(self.config.fov_margin_px)

    @cached_property
    def constraints(self) -> tuple[Constraint, ...]:
        """Every constraint of the problem, in the plan's order: per target its depth and field
        of view, the obstacles, the arm's reach (with ``reach``), the sphere pairs
        (``config.occlusion``: exact cone test, or eq. 47 as ``"<a>|<b>.separation"``), the
        circle pairs (``config.circle_separation``)."""
        cfg, intr, box = self.config, self.intr, self.box()
        out: list[Constraint] = []
        for i, g in enumerate(self.model):
            out += [Depth(i, g, cfg.depth_margin), FieldOfView(i, g, box, intr)]
        out += [ObstacleClearance(j, o) for j, o in enumerate(self.obstacles)]
        if self.reach is not None:
            out.append(ArmReach(self.reach))
        spheres = pairs(self.model, "sphere")
        mpx = cfg.occlusion_margin_px
        if cfg.occlusion == "exact":
            out += [SphereOcclusion(i, a, j, b, intr, mpx) for (i, a), (j, b) in spheres]
        elif cfg.occlusion == "paper":
            out += [Eq47Separation(i, a, j, b, intr, mpx) for (i, a), (j, b) in spheres]
        if cfg.circle_separation:
            out += [CircleSeparation(i, a, j, b, intr, mpx)
                    for (i, a), (j, b) in pairs(self.model, "circle")]
        return tuple(out)
