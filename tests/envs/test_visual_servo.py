"""The Gymnasium environment: the checker, the built-in laws as policies against the command
line's runs, seeding, replaced commands and bad arguments."""

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from conftest import SCENES
from gymnasium.utils.env_checker import check_env

import vs_mujoco.envs  # noqa: F401 -- registers the environment
from vs_mujoco.cli.main import main
from vs_mujoco.envs import ENV_ID, VisualServoEnv
from vs_mujoco.exceptions import InvalidArgumentError
from vs_mujoco.perception.extraction import STATUSES
from vs_mujoco.pipeline.run import run_pipeline
from vs_mujoco.scene.loader import load_scene

QUICK = SCENES / "quick.toml"


def _episode(env, policy, seed=None, max_steps=2000, infos=None):
    """Run one episode; (observations, rewards, last info, terminated, truncated); each
    step's info appended to ``infos`` if given."""
    obs, info = env.reset(seed=seed)
    seen, rewards = [obs], []
    infos = [] if infos is None else infos
    infos.append(info)
    for _ in range(max_steps):
        obs, r, term, trunc, info = env.step(policy(obs, info))
        seen.append(obs)
        infos.append(info)
        rewards.append(r)
        if term or trunc:
            return seen, rewards, info, term, trunc
    raise AssertionError("the episode did not end")


def law(obs, info):
    """The loop's own law as the policy: the twist it would send now."""
    return info["law_twist"]


def test_check_env_passes():
    """Gymnasium's checker, its render check included (the environment made through
    ``gymnasium.make``, so that it has a spec to make the other render modes from)."""
    env = gym.make(ENV_ID, scene=str(QUICK), render_mode="rgb_array").unwrapped
    check_env(env, skip_render_check=False)
    env.close()


def test_make_imports_the_package_by_its_module_form():
    env = gym.make(f"vs_mujoco.envs:{ENV_ID}", scene=str(QUICK), image=False)
    assert isinstance(env.unwrapped, VisualServoEnv)
    assert env.observation_space["features_px"].shape == (9,)  # 3 spheres, 3 features each
    env.close()


def test_ibvs_policy_gives_the_command_lines_run(tmp_path):
    """Classical IBVS as the policy: the same status, frames, per-frame joints and features
    and final error as ``vs-mujoco run --strategy ibvs`` on the same scene and seed."""
    assert main(["run", str(QUICK), "--strategy", "ibvs", "--out", str(tmp_path / "cli"),
                 "--quiet"]) == 0
    cli = json.loads((tmp_path / "cli" / "result.json").read_text())
    traj = np.load(tmp_path / "cli" / "trajectory.npz")
    env = gym.make(ENV_ID, scene=str(QUICK), strategy="ibvs")
    infos = []
    seen, rewards, info, term, trunc = _episode(env, law, infos=infos)
    res = env.unwrapped.stepper.result
    assert term and not trunc and info["status"] == cli["status"] == "converged"
    assert info["result"]["frames"] == cli["frames"] == len(traj["t"])
    assert info["result"]["final_error_px"] == cli["final_error_px"]
    for key in ("q", "qdot_cmd", "features_measured_px", "twist", "T_world_camera"):
        np.testing.assert_array_equal(res.record[key], traj[key], err_msg=key)
    # each step's observation is the frame the command line's run recorded there
    n = len(seen) - 1
    np.testing.assert_array_equal(np.array([o["q"] for o in seen[:n]]), traj["q"][:n])
    assert rewards[-1] > 0  # the convergence bonus
    # each step's FOV margin is the record's evaluation of that frame (evaluation.py)
    np.testing.assert_allclose([i["fov_margin_px"] for i in infos[:n]],
                               traj["fov_margin_px"][:n], rtol=0, atol=1e-9)
    env.close()


def test_planned_reference_as_policy_gives_the_planned_run():
    """The planned strategy's law as the policy (the reference exposed in the observation):
    the same run as the pipeline's planned one, frame for frame."""
    scene = load_scene(QUICK)
    ref_run = run_pipeline(scene, strategy="planned")
    env = VisualServoEnv(QUICK, strategy="planned", reference=True, image=False)
    seen, _, info, term, _ = _episode(env, law)
    res = env.unwrapped.stepper.result
    assert info["status"] == ref_run.status == "converged" and term
    assert res.frames == ref_run.loop.frames
    np.testing.assert_array_equal(res.record["q"], ref_run.loop.record["q"])
    np.testing.assert_array_equal(res.record["features_desired_px"][:len(seen) - 1],
                                  np.array([o["reference_px"] for o in seen[:-1]]))
    assert info["result"]["final_error_px"] == ref_run.record.final_error_px
    env.close()


def test_reset_with_a_seed_is_reproducible_bit_for_bit():
    env = VisualServoEnv(QUICK)
    rng_actions = np.random.default_rng(3).uniform(-0.05, 0.05, (6, 6))

    def run(seed):
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in rng_actions:
            out.append(env.step(a)[0])
        return out

    a, b, c = run(11), run(11), run(12)
    for oa, ob in zip(a, b, strict=True):
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k], err_msg=k)
    # another noise seed: other measured features
    assert not np.array_equal(a[2]["features_px"], c[2]["features_px"])
    env.close()


def test_the_action_replaces_the_law():
    """A zero twist keeps the camera where it is (the error stays; the joints' null-space
    motion goes on), and the record's twist is the action sent; joint velocities are clipped
    to the limits."""
    env = VisualServoEnv(QUICK, image=False)
    obs, info = env.reset()
    e0 = info["final_error_px"]
    assert np.linalg.norm(info["law_twist"]) > 0
    for _ in range(10):
        obs, _, term, trunc, info = env.step(np.zeros(6))
    assert not (term or trunc) and abs(info["final_error_px"] - e0) < 3.0
    rec = env.unwrapped.stepper.state.rows
    assert all(not np.any(t) for t in rec["twist"][:10])
    p = np.array([T[:3, 3] for T in rec["T_world_camera"]])
    assert np.max(np.linalg.norm(p - p[0], axis=1)) < 2e-3
    assert np.max(np.abs(obs["qdot"])) > 1e-3  # the self-motion
    env.close()
    env = VisualServoEnv(QUICK, image=False, action="joint_velocities")
    env.reset()
    big = np.full(7, 100.0)
    env.step(big)
    sent = env.unwrapped.stepper.state.rows["qdot_cmd"][0]
    v_max = env.unwrapped.stepper.ctx.kin.v_max
    assert np.all(np.abs(sent) <= v_max + 1e-12) and np.any(np.isclose(np.abs(sent), v_max))
    env.close()


def test_observation_is_nan_free_with_a_mask():
    env = VisualServoEnv(QUICK)
    obs, info = env.reset()
    assert obs["image"].dtype == np.uint8 and obs["image"].shape == (240, 320, 3)
    # frame 0: the measurement arrives at once (no latency), every target ok
    assert np.all(obs["measured"] == 1) and np.all(obs["target_status"] == STATUSES.index("ok"))
    assert np.all(np.isfinite(obs["features_px"])) and env.observation_space.contains(obs)
    assert info["fov_margin_px"] > 0
    assert env.render() is None  # no render mode
    env.close()


def test_render_gives_the_videos_composed_frame_and_leaves_no_file():
    """The video's frame: the camera panel scaled to the video's height (its width in
    proportion) beside the external view, the live strip below; the writer's file is removed
    when the episode ends."""
    from vs_mujoco.outputs.video import VIDEO_HEIGHT, external_size

    env = VisualServoEnv(QUICK, render_mode="rgb_array")
    _, info = env.reset()
    env.step(info["law_twist"])
    frame = env.render()
    cam_w = round(320 * VIDEO_HEIGHT / 240)
    assert frame.dtype == np.uint8 and frame.shape[0] > VIDEO_HEIGHT
    assert frame.shape[1] - cam_w - external_size(VIDEO_HEIGHT)[0] in range(8)  # padding
    folder = env.unwrapped._tmp.name
    assert len(list(Path(folder).iterdir())) == 1
    env.reset()
    assert not list(Path(folder).iterdir())
    env.close()
    assert not Path(folder).exists()


@pytest.mark.parametrize("kwargs, words", [
    ({}, "a scene or a family"),
    ({"scene": QUICK, "family": "fov"}, "a scene or a family"),
    ({"scene": QUICK, "action": "torque"}, "action must be one of"),
    ({"scene": QUICK, "render_mode": "human"}, "render_mode"),
    ({"family": "nope"}, "family must be one of"),
    ({"scene": QUICK, "strategy": "nope"}, "unknown strategy"),
])
def test_bad_arguments_are_refused(kwargs, words):
    with pytest.raises(InvalidArgumentError, match=words):
        VisualServoEnv(**kwargs)


def test_a_family_env_makes_one_scene_per_seed(tmp_path):
    env = VisualServoEnv(family="rotation", kind="circles", seed=9400, image=False,
                         scene_dir=tmp_path)
    assert env.scene.name == "rotation_circles_09400"
    env.reset()
    assert env.scene.name == "rotation_circles_09400"
    env.reset()
    assert env.scene.name == "rotation_circles_09401"
    env.reset(seed=9400)
    assert env.scene.name == "rotation_circles_09400"
    env.step(env.action_space.sample())
    env.close()


def test_a_non_finite_action_ends_the_episode_as_diverged_and_sends_nothing_non_finite():
    env = VisualServoEnv(QUICK, image=False)
    env.reset()
    env.step(env.unwrapped.stepper.law_twist)
    _, _, term, trunc, info = env.step(np.array([0.01, np.nan, 0, 0, 0, 0]))
    assert term and not trunc and info["status"] == "diverged"
    assert "non-finite camera twist" in info["message"]
    rec = env.unwrapped.stepper.result.record
    assert np.all(np.isfinite(rec["qdot_cmd"])) and not np.any(rec["qdot_cmd"][-1])
    assert rec["braking"][1] and info["result"]["end_frame"] == 1
    with pytest.raises(InvalidArgumentError, match="call reset"):
        env.step(np.zeros(6))
    with pytest.raises(InvalidArgumentError, match="shape"):
        env.reset()
        env.step(np.zeros(5))
    env.close()


def test_a_six_joint_arm_has_six_joint_observations_and_actions():
    """The UR5's two-circle scene: ``q``, ``qdot`` and the joint-velocity action have one
    entry per arm joint (6), the action box is the UR5's URDF velocity limits (the twist's,
    what those give at the initial configuration), and the first
    observation lies in the observation space; a step with the loop's own twist keeps it so."""
    from vs_mujoco.sim.robot import Kinematics

    scene = load_scene(SCENES / "ur5_two_circles.toml")
    assert len(scene.robot.arm_joints) == 6
    env = VisualServoEnv(SCENES / "ur5_two_circles.toml", image=False, action="joint_velocities")
    assert env.observation_space["q"].shape == (6,) and env.observation_space["qdot"].shape == (6,)
    np.testing.assert_array_equal(env.action_space.high,
                                  Kinematics(scene.camera.T_hand_camera, scene.robot).v_max)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs), {k: np.shape(v) for k, v in obs.items()}
    np.testing.assert_allclose(obs["q"], scene.initial_q, atol=1e-9)
    twist_env = VisualServoEnv(SCENES / "ur5_two_circles.toml", image=False)
    # the UR5 publishes no Cartesian limits: each twist component's bound is the largest the
    # joint velocity box gives at the initial configuration (a linear programme per component)
    from scipy.optimize import linprog

    kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
    J = kin.camera_jacobian(scene.initial_q)
    best = [-linprog(-J[k], bounds=list(zip(-kin.v_max, kin.v_max, strict=True))).fun
            for k in range(6)]
    np.testing.assert_allclose(twist_env.action_space.high, best, rtol=1e-9)
    np.testing.assert_allclose(twist_env.action_space.low, -np.asarray(best), rtol=1e-9)
    obs, info = twist_env.reset(seed=0)
    obs, *_ = twist_env.step(np.asarray(info["law_twist"]))
    assert twist_env.observation_space.contains(obs)
    env.close()
    twist_env.close()
