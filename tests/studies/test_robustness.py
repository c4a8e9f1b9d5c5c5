"""The robustness study's pieces (vs_mujoco.studies.robustness): its scene variants load with the
fields they set, a run is written once and resumed, and the aggregate counts what ran."""

from pathlib import Path

import numpy as np
import pytest
from brute_force import wilson_bounds

from vs_mujoco.scene.loader import load_scene
from vs_mujoco.studies.robustness import (
    FEATURE_CHOICES,
    IMPERFECTIONS,
    Condition,
    RunTask,
    conditions,
    run_task,
    scene_variant,
    study_figure,
    summarise,
)

ROOT = Path(__file__).resolve().parents[2]
QUICK = (ROOT / "scenes" / "quick.toml").read_text()


@pytest.mark.parametrize("name", list(IMPERFECTIONS))
def test_every_condition_gives_a_scene_with_its_field(tmp_path, name):
    lv = IMPERFECTIONS[name][1][-1]
    c = Condition(name, lv)
    p = tmp_path / "s.toml"
    p.write_text(scene_variant(QUICK, c.camera_fields(), FEATURE_CHOICES["moments"]))
    s = load_scene(p)
    cam = s.camera
    assert s.features.sphere == "moments" and s.features.circle == "moments"
    got = {"feature_noise": cam.feature_noise_px, "image_noise": cam.image_noise_sigma,
           "blur": cam.blur_px, "distortion_known": cam.distortion_estimate[0],
           "distortion_ignored": cam.distortion[0], "latency": cam.latency_frames,
           "drops": cam.drop_probability, "desired_frames": cam.desired_frames}
    if name == "hand_eye":
        rel = np.linalg.inv(cam.T_hand_camera) @ cam.T_hand_camera_believed
        ang = np.degrees(np.arccos(np.clip((np.trace(rel[:3, :3]) - 1) / 2, -1, 1)))
        assert ang == pytest.approx(lv)
    else:
        assert got[name] == pytest.approx(lv)
    if name == "distortion_ignored":
        assert cam.distortion_estimate == (0.0,) * 5


def test_the_baseline_is_the_scene_as_written(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(scene_variant(QUICK, Condition("none", 0.0).camera_fields(),
                               FEATURE_CHOICES["paper"]))
    a, b = load_scene(p), load_scene(ROOT / "scenes" / "quick.toml")
    assert a.camera.feature_noise_px == b.camera.feature_noise_px == 0.3
    assert a.features == b.features


def test_conditions_share_one_baseline():
    cs = conditions(quick=True)
    assert cs[0] == Condition("none", 0.0)
    # the baseline, and feature noise set to 0; every other axis's first level is the baseline
    assert [c.name for c in cs if c.level == IMPERFECTIONS.get(c.imperfection, [0, [0.0]])[1][0]
            ] == ["none=0", "feature_noise=0"]
    assert len(cs) == 2 + sum(len(v[2]) - 1 for v in IMPERFECTIONS.values())


def test_a_run_is_written_once_and_resumed(tmp_path):
    t = RunTask(str(tmp_path), "quick", QUICK, Condition("latency", 2.0), "paper", "planned")
    row = run_task(t)
    assert row["status"] == "converged" and row["success"]
    assert (tmp_path / row["scene_file"]).is_file()
    f = tmp_path / "runs" / "quick" / "latency=2" / "paper" / "planned.json"
    stamp = f.stat().st_mtime_ns
    assert run_task(t) == row and f.stat().st_mtime_ns == stamp



def test_summary_counts_and_the_figure(tmp_path, saved_figures):
    """The summary's counts from five rows, and the figure read back from its artists: in
    the latency column, paper/planned's points at levels 0 and 4 are 50 % and 0 % with their
    Wilson bars (9.45-90.55 %, 0-65.76 %), moments/planned's at 4 is 100 % (20.65-100 %); the
    pose errors below are 1 mm where a run succeeded and missing (NaN) where none did."""
    def row(im, lv, ok, fs="paper", st="planned"):
        return {"imperfection": im, "level": lv, "features": fs, "strategy": st,
                "success": ok, "failure": "" if ok else "timeout", "pose_error_m": 0.001,
                "pose_error_deg": 0.1, "time_to_converge_s": 1.0 if ok else None}

    rows = [row("none", 0.0, True), row("none", 0.0, False), row("latency", 4.0, False),
            row("latency", 4.0, False), row("latency", 4.0, True, "moments")]
    s = summarise(rows)
    pts = {p["level"]: p for p in s["latency"]["series"]["paper/planned"]}
    assert (pts[0.0]["success"], pts[0.0]["runs"]) == (1, 2)  # the shared baseline
    assert (pts[4.0]["success"], pts[4.0]["runs"]) == (0, 2)
    assert pts[4.0]["failures"] == {"timeout": 2}
    lo, hi = pts[4.0]["interval_95"]
    assert lo == 0.0 and 0.6 < hi < 0.7  # Wilson, 0 of 2
    assert s["latency"]["series"]["moments/planned"][0]["level"] == 4.0
    png = study_figure(s, tmp_path / "r.png", "test")
    assert png.is_file()
    fig = saved_figures["r.png"]
    top = [ax for ax in fig.axes if ax.get_title() == "latency"]
    assert len(top) == 1
    bars = {c.get_label(): c for c in top[0].containers}
    assert set(bars) == {"paper/planned", "moments/planned"}
    expected = {"paper/planned": [(0.0, 1, 2), (4.0, 0, 2)], "moments/planned": [(4.0, 1, 1)]}
    for key, pts in expected.items():
        line, _, (segs,) = bars[key].lines
        x, y = line.get_data()
        np.testing.assert_allclose(np.round(x), [p[0] for p in pts])  # set apart by < 0.5
        np.testing.assert_allclose(y, [100 * k / n for _, k, n in pts])
        ends = np.array([[seg[0, 1], seg[1, 1]] for seg in segs.get_segments()])
        np.testing.assert_allclose(np.sort(ends, axis=1),
                                   [[100 * v for v in wilson_bounds(k, n)] for _, k, n in pts],
                                   atol=1e-9)
    bottom = fig.axes[len(fig.axes) // 2 + fig.axes.index(top[0])]
    errors = {ln.get_label(): ln.get_ydata() for ln in bottom.get_lines()}
    np.testing.assert_allclose(errors["paper/planned"], [1.0, np.nan])
    np.testing.assert_allclose(errors["moments/planned"], [1.0])


def test_an_interrupted_run_leaves_no_row(tmp_path, monkeypatch):
    """A run that ended ``interrupted`` (a signal in its loop) is not a result: no row is
    written, so the study stops and a rerun runs it again."""
    import types

    import vs_mujoco.pipeline.run as pipeline
    from vs_mujoco.servo.records import RunRecord, Status
    from vs_mujoco.servo.signals import Interrupted

    def interrupted(scene, strategy):
        rec = RunRecord(scene.name, str(scene.path), scene.sha256, "0", 0, strategy,
                        Status.INTERRUPTED)
        return types.SimpleNamespace(record=rec)

    monkeypatch.setattr(pipeline, "run_pipeline", interrupted)
    t = RunTask(str(tmp_path), "quick", QUICK, Condition("latency", 2.0), "paper", "planned")
    with pytest.raises(Interrupted):
        run_task(t)
    assert not (tmp_path / "runs").exists()  # rows live there; none was written


def test_a_scene_that_already_sets_what_the_variant_sets_is_refused():
    """The variant adds its fields; a scene that has them (or lacks a [camera] table) is bad
    input, named with what to remove."""
    from vs_mujoco.exceptions import InvalidArgumentError

    with pytest.raises(InvalidArgumentError, match=r"no \[camera\] table"):
        scene_variant('name = "x"\n', {"blur_px": 1.0}, {})
    with pytest.raises(InvalidArgumentError, match="already sets one of"):
        scene_variant(scene_variant(QUICK, {"blur_px": 1.0}, {}), {"blur_px": 2.0}, {})
    with pytest.raises(InvalidArgumentError, match=r"already has a \[features\] table"):
        scene_variant(scene_variant(QUICK, {}, FEATURE_CHOICES["moments"]), {},
                      FEATURE_CHOICES["paper"])
