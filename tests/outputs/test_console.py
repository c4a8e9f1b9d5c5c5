"""What the CLI prints (outputs/console.py), from records whose numbers are set here: the
paper's units (cm, deg) beside SI, converted once, and the lines that appear only where
their values exist."""

from types import SimpleNamespace

import numpy as np

from vs_mujoco.geometry.frames import transform_from_rotvec
from vs_mujoco.outputs.console import print_estimate, print_plan, print_result
from vs_mujoco.servo.records import (
    EstimateSummary,
    Margins,
    PlanSummary,
    PoseError,
    RunRecord,
    Status,
    Tracking,
)

# the estimate 1.2 cm (0.012 m, along z) and 2 deg (about x) from the truth
T_TRUE = transform_from_rotvec(np.array([0.0, 0.1, 0.0]), np.array([0.05, 0.0, 0.2]))
T_EST = T_TRUE @ transform_from_rotvec(np.array([np.radians(2.0), 0, 0]),
                                       np.array([0.0, 0.0, 0.012]))


def _summary(**kw):
    return EstimateSummary(T_EST, T_TRUE, 42, True, "stationary", 0.123456, 0.5, 7, **kw)


def test_the_estimate_in_cm_and_degrees(capsys):
    """The estimate's error, 1.2 cm and 2 deg, printed in cm and m and deg; the translation
    in cm; the uncertainty line with its sigmas (2.5 mm, 0.3 deg); ambiguity lists every
    candidate in cm."""
    T2 = transform_from_rotvec(np.zeros(3), np.array([0.01, -0.02, 0.3]))
    rec = _summary(sigma_t_m=0.0025, sigma_r_rad=np.radians(0.3), ambiguous=True,
                   candidates=((T_EST, 0.2), (T2, 0.7)), choice="the reachable one").to_dict()
    rec["iterations"] = 42
    print_estimate("quick", rec)
    out = capsys.readouterr().out.splitlines()
    assert out[0] == ("quick: VVS stationary after 42 iterations, final residual 0.123 px "
                      "(noise +-0.5 px, seed 7, estimate K)")
    t_cm = 100 * T_EST[:3, 3]
    assert out[2].startswith("  t estimated (" + ", ".join(f"{x:9.4f}" for x in t_cm) + ") cm")
    assert out[3] == "  error: 1.200 cm (0.01200 m), 2.000 deg"
    assert out[4] == ("  uncertainty under the feature noise (1 sigma, worst direction): "
                      "0.25 cm (0.0025 m), 0.30 deg")
    assert out[5].startswith("  AMBIGUOUS: 2 distinct poses")
    assert out[7].endswith("(   1.0000,   -2.0000,   30.0000) cm, residual 0.700 px")
    assert out[8] == "  estimate: the reachable one"
    # without noise model, ambiguity or choice: four lines
    print_estimate("quick", _summary().to_dict())
    assert len(capsys.readouterr().out.splitlines()) == 4


def test_a_run_record_in_cm_and_degrees(capsys, tmp_path):
    """A converged run: status, the estimate's 1.20 cm and 2.00 deg, the plan's length in
    cm, the loop's frames and rate, the final pose error, the margins (n/a where there is
    none, the obstacle line only with an obstacle) and the tracking line."""
    r = RunRecord(
        scene="quick", scene_file="q.toml", scene_sha256="0", version="0", seed=0,
        strategy="planned", status=Status.CONVERGED, warnings=("figures: disk full",),
        estimate=_summary(),
        plan=PlanSummary(b=np.zeros((1, 4)), d=np.zeros((1, 3)), g_star=0.25, feasible=True,
                         path_length_m=0.3456, num_seg=17, planning_time_s=1.5,
                         binding=("fov",), notes=()),
        frames=300, simulated_time_s=10.0, loop_wall_time_s=20.0, loop_rate_hz=15.0,
        final_error_px=0.456, final_error_frame=290,
        final_pose_error=PoseError(0.0031, np.radians(0.5)),
        min_margins=Margins(fov_px=12.34, target_depth_m=0.4567, joint_limit_rad=0.1234),
        tracking=Tracking(time_to_converge_s=9.5, executed_path_length_m=0.40,
                          smoothed_path_length_m=0.38))
    print_result(r, tmp_path / "o")
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "quick (planned): converged"
    assert out[1] == "  warning: figures: disk full"
    assert out[2] == "  estimate error 1.20 cm, 2.00 deg"
    assert out[3] == "  plan: g* = 0.2500, length 34.56 cm, 17 segments, 1.50 s"
    assert out[4] == "  300 frames, 10.00 s simulated, 20.0 s wall (15.0 Hz)"
    assert out[5] == ("  final error 0.46 px at frame 290; pose error 0.31 cm (0.0031 m), "
                      "0.50 deg")
    assert out[6] == ("  min margins: FOV 12.3 px, occlusion gap n/a, target depth 0.457 m, "
                      "joint limit 0.123 rad")
    assert out[7] == ("  tracking: converged in 9.50 s simulated; path 40.0 cm executed (raw), "
                      "38.0 cm smoothed")
    assert out[8] == f"  wrote {tmp_path / 'o'}/"
    # a run that ended before the loop: the status and why, nothing of the loop
    r0 = RunRecord(scene="quick", scene_file="q.toml", scene_sha256="0", version="0", seed=0,
                   strategy="ibvs", status=Status.ESTIMATION_FAILED, message="no target")
    print_result(r0, tmp_path / "o")
    assert capsys.readouterr().out.splitlines() == [
        "quick (ibvs): estimation_failed -- no target", f"  wrote {tmp_path / 'o'}/"]


def test_a_plan_names_its_tightest_sampled_margins(capsys):
    """The tightest constraints listed are the sampled ones (no polynomial bound); lengths
    in cm and m."""
    def c(name, margin, unit, w, poly):
        return SimpleNamespace(name=name, margin_min=margin, unit=unit, w_margin=w,
                               poly_min=poly)

    def plan(g, ok, binding):
        return SimpleNamespace(g_star=g, feasible=ok, binding=binding, planning_time_s=0.5,
                               evaluations=12, length_m=0.1234, num_seg=6, notes=("a note",),
                               path=SimpleNamespace(b=np.array([[0.1, 0.2]]),
                                                    d=np.array([[0.0, -0.5]])))

    print_plan("s", plan(-0.01, False, [c("fov", -3.0, "px", 0.5, None),
                                        c("depth", 0.1, "m", 0.2, 0.05)]),
               plan(0.2, True, [c("occlusion", 4.25, "px", 0.75, None)]))
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "s: straight path g* = -0.0100 (INFEASIBLE); tightest: fov -3 px at w = 0.50"
    assert out[1] == ("  planned: g* = 0.2000 (feasible) in 0.50 s, 12 evaluations; tightest: "
                      "occlusion 4.25 px at w = 0.75")
    assert out[3] == "  path length 12.34 cm (0.1234 m), num_seg 6"
    assert out[4] == "  note: a note"
