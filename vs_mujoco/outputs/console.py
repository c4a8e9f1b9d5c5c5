"""What the CLI prints: each command's outcome in the paper's units (r in rad, t in cm) with SI
beside it, from the typed records."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from vs_mujoco.servo.records import Margins, RunRecord, Tracking
from vs_mujoco.sim.windowed import is_software_renderer

if TYPE_CHECKING:
    from vs_mujoco.planning.plan import Plan

__all__ = ["print_estimate", "print_plan", "print_result"]


def print_estimate(name: str, rec: dict) -> None:
    e, t, d = rec["estimated"], rec["true"], rec["difference"]

    def vec(v: ArrayLike, fmt: str = "{:9.4f}") -> str:
        return "(" + ", ".join(fmt.format(x) for x in np.asarray(v)) + ")"

    print(f"{name}: VVS {rec['stop']} after {rec['iterations']} iterations, final residual "
          f"{rec['final_residual_px']:.3f} px (noise +-{rec['noise_px']} px, seed {rec['seed']}, "
          f"{rec['intrinsics']} K)")
    print(f"  r estimated {vec(e['rotation_vector'])} rad   true {vec(t['rotation_vector'])}")
    print(f"  t estimated {vec(e['translation_cm'])} cm    true {vec(t['translation_cm'])}")
    print(f"  error: {100 * d['translation_error_m']:.3f} cm ({d['translation_error_m']:.5f} m), "
          f"{d['rotation_error_deg']:.3f} deg")
    if (u := rec.get("uncertainty")) is not None:
        print(f"  uncertainty under the feature noise (1 sigma, worst direction): "
              f"{u['sigma_t_cm']:.2f} cm ({u['sigma_t_m']:.4f} m), {u['sigma_r_deg']:.2f} deg")
    if rec["ambiguous"]:
        print(f"  AMBIGUOUS: {len(rec['candidates'])} distinct poses explain the desired view:")
        for c in rec["candidates"]:
            print(f"    r {vec(c['rotation_vector'])} t {vec(100 * np.asarray(c['translation_m']))}"
                  f" cm, residual {c['residual_px']:.3f} px")
    if rec.get("choice"):
        print(f"  estimate: {rec['choice']}")


def print_plan(name: str, straight: Plan, plan: Plan) -> None:
    def worst(p: Plan) -> str:
        return ", ".join(f"{c.name} {c.margin_min:.3g} {c.unit} at w = {c.w_margin:.2f}"
                         for c in p.binding if c.poly_min is None)

    print(f"{name}: straight path g* = {straight.g_star:.4f} "
          f"({'feasible' if straight.feasible else 'INFEASIBLE'}); tightest: {worst(straight)}")
    print(f"  planned: g* = {plan.g_star:.4f} ({'feasible' if plan.feasible else 'INFEASIBLE'}) "
          f"in {plan.planning_time_s:.2f} s, {plan.evaluations} evaluations; tightest: "
          f"{worst(plan)}")
    print(f"  b = {np.array2string(plan.path.b.ravel(), precision=4)}, d = "
          f"{np.array2string(plan.path.d.ravel(), precision=4)} m")
    print(f"  path length {100 * plan.length_m:.2f} cm ({plan.length_m:.4f} m), num_seg "
          f"{plan.num_seg}")
    for n in plan.notes:
        print(f"  note: {n}")


def print_result(r: RunRecord, out: Path) -> None:
    print(f"{r.scene} ({r.strategy}): {r.status}"
          + (f" -- {r.message}" if r.message else ""))
    for w in r.warnings:
        print(f"  warning: {w}")
    if r.estimate:
        dt, dr = r.estimate.error
        print(f"  estimate error {100 * dt:.2f} cm, {float(np.rad2deg(dr)):.2f} deg")
    if r.plan:
        p = r.plan
        print(f"  plan: g* = {p.g_star:.4f}, length {100 * p.path_length_m:.2f} cm, "
              f"{p.num_seg} segments, {p.planning_time_s:.2f} s")
    if r.frames:
        m, pe = r.min_margins or Margins(), r.final_pose_error
        gl = r.renderer or {}
        print(f"  {r.frames} frames, {r.simulated_time_s:.2f} s simulated, "
              f"{r.loop_wall_time_s:.1f} s wall ({r.loop_rate_hz:.1f} Hz)"
              + (f"; rendered on the CPU ({gl['renderer']})" if is_software_renderer(gl)
                 else ""))
        fe = r.final_error_px
        print("  final error " + (f"{fe:.2f} px at frame {r.final_error_frame}"
                                  if fe is not None else "n/a")
              + (f"; pose error {100 * pe.translation_m:.2f} cm ({pe.translation_m:.4f} m), "
                 f"{pe.rotation_deg:.2f} deg" if pe is not None else ""))

        def f(v: float | None, fmt: str) -> str:
            return "n/a" if v is None else fmt.format(v)

        print(f"  min margins: FOV {f(m.fov_px, '{:.1f} px')}, occlusion gap "
              f"{f(m.occlusion_gap_px, '{:.1f} px')}, target depth "
              f"{f(m.target_depth_m, '{:.3f} m')}, joint limit "
              f"{f(m.joint_limit_rad, '{:.3f} rad')}"
              + (f", obstacle {m.obstacle_distance_m:.3f} m"
                 if m.obstacle_distance_m is not None else ""))
        tr = r.tracking or Tracking()
        if tr.executed_path_length_m is not None and tr.smoothed_path_length_m is not None:
            print(f"  tracking: converged in {f(tr.time_to_converge_s, '{:.2f} s')} simulated; "
                  f"path {100 * tr.executed_path_length_m:.1f} cm executed (raw), "
                  f"{100 * tr.smoothed_path_length_m:.1f} cm smoothed"
                  + (f", {100 * tr.path_length_m:.1f} cm tracked path; largest deviation "
                     f"from it {100 * tr.max_deviation_m:.2f} cm (its end, the estimate, "
                     f"is {100 * tr.estimate_end_error_m:.2f} cm off the true goal)"
                     if tr.max_deviation_m is not None and tr.path_length_m is not None
                     and tr.estimate_end_error_m is not None else ""))
    print(f"  wrote {out}/")
