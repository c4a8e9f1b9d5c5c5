"""Loop, planner and estimator cost on this machine. Prints, and writes JSON and a markdown
table. Benchmarks are scripts: no test asserts a time.

* Per camera frame, for the three-sphere and the two-circle scenes at 800 x 600 and
  640 x 480 (intrinsics scaled), with each windowed-render route of ``--routes``
  (``camera.render_window``: exact, frustum, full), ``--rounds`` runs each, the routes
  interleaved in alternating order: render, feature extraction, control (features,
  interaction matrix, Jacobian, least squares), physics between frames, the run record; the
  whole loop in frames per second (median over rounds, and each round's); the loop's time
  over the full-frame render's alone (measured in the same run: the machine-independent
  figure); and the rest of the loop (its frame time less its render) against the budget a
  loop of at most one full render leaves it (the full-frame render alone less the route's
  windowed render alone). Measured on a real closed-loop run (planned, no video) of
  ``--frames`` frames (two_circles: to its end), and what the loop rendered (full frames,
  windows).
* The floor, on the first run's poses: the full-frame render alone and each route's
  windowed render alone (``Simulation.capture`` on the windows the loop predicts), each on
  its own simulation over all the poses, two rounds in alternating order, the least kept;
  the extraction alone on the full frames; and the render split (nothing drawn, the floor
  alone, the targets alone; in a one-tile framebuffer, nothing and the targets) at
  800 x 600.
* What the geom culling saves: one box per target with and without it, per route.
* The full-frame render with the spheres tessellated as the scene has them and far coarser
  (16, 32, 64 slices): what a tessellation chosen per sphere and frame could save at most.
* The windowed render's cost model, per route: one call's least time (of 5) for 96 random
  boxes at 12 poses, fitted to [1, pixels, target geoms drawn] (``RenderCost``).
* Render with 4x multisampling: its cost and what it buys in feature accuracy (largest
  centroid error against the analytic projection over the run's poses).
* Planning time for both paper scenes (``--repeats`` runs) and for random scenes.
* VVS estimation time and iterations on both paper scenes.
* The closed loop with the run's video written (``run`` without ``--no-video``), at 800 x 600.
* ``vs-mujoco sweep`` throughput: scenes per minute at 320 x 240 with ``--jobs 2``
  (``--sweep`` sphere scenes, seeds 900..).
* The GL vendor and renderer strings (``renderer``) and the load average at the start.

``--loop-only``: the loop, floor, cost-model, tessellation, video and sweep sections only.

The stage times include ``evaluation``: ground truth and margins computed after the loop
(not part of the loop's frames per second).

    python scripts/benchmark.py [--frames 150] [--repeats 5] [--random 10] [--sweep 12]
                                [--routes exact,frustum,full] [--rounds 2] [--loop-only]
                                [--out out/bench]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import time
from pathlib import Path

import numpy as np

from vs_mujoco.geometry.camera import Intrinsics
from vs_mujoco.geometry.targets import project_targets, targets_in_frame
from vs_mujoco.perception.extraction import detect_targets
from vs_mujoco.pipeline.estimate import estimate_scene
from vs_mujoco.pipeline.run import run_pipeline
from vs_mujoco.planning.optimize import plan_path
from vs_mujoco.planning.scene_planner import planning_problem
from vs_mujoco.scene.loader import load_scene
from vs_mujoco.sim.robot import Kinematics
from vs_mujoco.sim.simulation import Simulation
from vs_mujoco.sim.views import resolve_views
from vs_mujoco.sim.windowed import RENDER_KINDS, TILE_PX
from vs_mujoco.studies.random_scenes import random_scene

ROOT = Path(__file__).resolve().parent.parent


def scaled(scene, w, h, **camera):
    s = w / scene.camera.intrinsics.width

    def k(i):
        return Intrinsics(i.fx * s, i.fy * s, (i.cx + 0.5) * s - 0.5, (i.cy + 0.5) * s - 0.5, w, h)

    cam = dataclasses.replace(scene.camera, intrinsics=k(scene.camera.intrinsics),
                              intrinsics_estimate=k(scene.camera.intrinsics_estimate), **camera)
    return dataclasses.replace(scene, camera=cam)


def with_route(scene, route: str):
    """The scene with its windows rendered by ``route`` (``camera.render_window``)."""
    return dataclasses.replace(scene, camera=dataclasses.replace(scene.camera,
                                                                 render_window=route))


def loop_cost(scene, frames: int, route: str) -> dict:
    """The loop's cost per frame on a planned run of ``scene`` with its windows rendered by
    ``route`` (``frames`` > 0: its time limit cut to that many frames; 0: the scene's own, the
    run to its end), and the run's joint positions (for :func:`render_alone`)."""
    scene = with_route(scene, route)
    kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
    views = resolve_views(scene, kin)
    if frames > 0:
        scene = dataclasses.replace(scene, controller=dataclasses.replace(
            scene.controller, time_limit=frames / scene.controller.camera_rate_hz))
    with Simulation(scene) as sim:
        result = run_pipeline(scene, kin=kin, views=views, sim=sim)
    res = result.loop
    if res is None:
        raise SystemExit(f"{scene.name}: the loop did not run: {result.record.message}")
    n = res.frames
    ms = {k: 1000 * v / n for k, v in res.stage_time_s.items()}
    loop = res.wall_time_s / n
    kinds = np.bincount(res.record["render_kind"], minlength=len(RENDER_KINDS))
    return {"route": route, "frames": n, "stage_ms": ms, "loop_ms": 1000 * loop,
            "loop_fps": 1 / loop, "status": str(result.record.status),
            "loop_render_kinds": dict(zip(RENDER_KINDS, kinds.tolist(), strict=True)),
            "rendered_share_of_pixels": float(np.mean(res.record["rendered_px"]))
            / (scene.camera.intrinsics.width * scene.camera.intrinsics.height),
            "q": res.record["q"]}


def loop_summary(runs: list[dict], full_render_ms: float) -> dict:
    """The medians over rounds of :func:`loop_cost`'s results for one route, with each
    round's frames per second and the loop's time over ``full_render_ms`` (the full-frame
    render alone in the same run)."""
    fps = [r["loop_fps"] for r in runs]
    loop_ms = float(np.median([r["loop_ms"] for r in runs]))
    return {"rounds": len(runs), "frames": runs[0]["frames"], "loop_fps": float(np.median(fps)),
            "loop_fps_rounds": fps, "loop_ms": loop_ms,
            "loop_over_render": loop_ms / full_render_ms,
            "stage_ms": {k: float(np.median([r["stage_ms"][k] for r in runs]))
                         for k in runs[0]["stage_ms"]},
            "loop_render_kinds": runs[0]["loop_render_kinds"],
            "rendered_share_of_pixels": runs[0]["rendered_share_of_pixels"],
            "status": runs[0]["status"]}


def loop_budget(entry: dict, route: str, summary: dict) -> dict:
    """For a loop whose frames cost at most one full-frame render: ``budget_ms``, what the
    route's render alone (``entry``, :func:`render_alone`) leaves of the full render alone
    for everything else the loop does, and ``rest_ms``, what everything else took in the loop
    (``summary``, :func:`loop_summary`: the frame time less its render stage); ms per
    frame."""
    alone = entry["full_render_ms"] if route == "full" else entry[f"{route}_render_ms"]
    return {"budget_ms": entry["full_render_ms"] - alone,
            "rest_ms": summary["loop_ms"] - summary["stage_ms"]["render"]}


def render_alone(scene, qs, routes, rounds: int = 2) -> dict:
    """On a run's joint positions ``qs``: the full-frame render alone, and the loop's render
    (``Simulation.capture`` on the search windows predicted from the previous frame, as the
    loop does) by each of ``routes``, each on its own simulation over all the poses, in
    ``rounds`` rounds of alternating order (the least time of each kept: the machine is
    shared); then the extraction alone on the full frames in order. ms per frame, and the
    share of the pixels each route read back."""
    from vs_mujoco.servo.loop import next_windows

    colors = [t.color for t in scene.targets]
    images, wins, win, prev = [], [], None, None
    with Simulation(with_route(scene, "full")) as sim:
        for q in qs:
            sim.set_q(q)
            img = sim.render_camera().copy()
            images.append(img)
            wins.append(win)
            dets = detect_targets(img, scene.targets, windows=win)
            win = next_windows(prev, dets, img.shape, colors)
            prev = dets
    H, W = images[0].shape[:2]
    order = ["full", *routes]
    best = dict.fromkeys(order, float("inf"))
    px = dict.fromkeys(order, 0)
    for k in range(rounds):
        for r in (order if k % 2 == 0 else order[::-1]):
            with Simulation(with_route(scene, r)) as sim:
                sim.render_camera()  # the first call sets up the context
                t, n = 0.0, 0
                for q, w in zip(qs, wins, strict=True):
                    sim.set_q(q)
                    t0 = time.perf_counter()
                    n += sim.capture(None if r == "full" else w).rendered_px
                    t += time.perf_counter() - t0
            best[r], px[r] = min(best[r], t), n
    out = {"full_render_ms": 1000 * best["full"] / len(qs),
           "extraction_only_ms": 1000 * extraction_alone(scene, images)}
    for r in routes:
        out[f"{r}_render_ms"] = 1000 * best[r] / len(qs)
        out[f"{r}_share_of_pixels"] = px[r] / (len(qs) * H * W)
    return out


def render_cost_fit(scene, route: str, poses: int = 12, boxes: int = 8, repeats: int = 5
                    ) -> dict:
    """The windowed render's cost model measured for ``route``: random boxes at ``poses``
    poses between the views, each rendered alone (``Simulation.render_boxes``, the geoms it
    cannot show left out) ``repeats`` times, the least time kept (the machine is shared);
    least squares of the time against [1, the route's area of the box, the target and
    obstacle geoms drawn]: the fixed part [ms], per pixel [ns] and per geom [ms], and the
    call and geom costs in pixels (``RenderCost`` of vs_mujoco.sim.windowed)."""
    from vs_mujoco.sim.windowed import RenderCost

    scene = with_route(scene, route)
    kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
    views = resolve_views(scene, kin)
    intr = scene.camera.intrinsics
    H, W = intr.height, intr.width
    cost = RenderCost.for_route(route)
    rng = np.random.default_rng(0)
    rows, ms = [], []
    with Simulation(scene) as sim:
        used = sim.render_cost
        for a in np.linspace(0, 1, poses):
            sim.set_q((1 - a) * views.q_initial + a * views.q_desired)
            sim.culling.update(sim.data, sim.camera_pose())
            for _ in range(boxes):
                w, h = int(rng.integers(16, W * 5 // 8)), int(rng.integers(16, H * 2 // 3))
                x0, y0 = int(rng.integers(0, W - w)), int(rng.integers(0, H - h))
                box = (x0, y0, x0 + w, y0 + h)
                best = float("inf")
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    sim.render_boxes([box])
                    best = min(best, time.perf_counter() - t0)
                rows.append([1.0, cost.area(box, (H, W)), sim.culling.count(box)])
                ms.append(1000 * best)
    A, y = np.array(rows), np.array(ms)
    (fixed, per_px, per_geom), *_ = np.linalg.lstsq(A, y, rcond=None)
    fit = A @ np.array([fixed, per_px, per_geom])
    return {"route": route, "samples": len(y), "fixed_ms": float(fixed),
            "ns_per_px": 1e6 * float(per_px), "ms_per_geom": float(per_geom),
            "residual_ms_rms": float(np.sqrt(np.mean((y - fit) ** 2))),
            "call_cost_px": float(fixed / per_px) if per_px > 0 else float("inf"),
            "geom_cost_px": float(per_geom / per_px) if per_px > 0 else float("inf"),
            "used": {"call_px": used.call_px, "geom_px": used.geom_px}}


def culling_gain(scene, n: int = 40, repeats: int = 3) -> dict:
    """What leaving out the geoms a box cannot show saves: at ``n`` poses near the straight
    path, one box per target (its ellipse grown by 12 px, one call each), rendered with the
    culling and with every geom drawn, in alternating order, the least of ``repeats`` each;
    the median over the poses [ms per frame], for each windowed route."""
    from vs_mujoco.perception.windows import ellipse_box
    from vs_mujoco.studies.straight_path import poses_between

    poses = poses_between(scene, n, 2)
    out = {}
    for route in ("exact", "frustum"):
        t: dict[str, list[float]] = {"culled": [], "every_geom": []}
        with Simulation(with_route(scene, route)) as sim:
            culled = sim.culling.keep

            def every(scn, boxes):
                return [list(range(scn.ngeom))] * len(boxes)

            for k, q in enumerate(poses):
                sim.set_q(q)
                full = sim.render_camera()
                boxes = [b for b in (ellipse_box(d.ellipse_px, 12.0, full.shape)
                                     for d in detect_targets(full, scene.targets)
                                     if d.ellipse_px is not None) if b is not None]
                for mode in (("culled", "every_geom") if k % 2 == 0
                             else ("every_geom", "culled")):
                    sim.culling.keep = culled if mode == "culled" else every
                    best = float("inf")
                    for _ in range(repeats):
                        t0 = time.perf_counter()
                        sim.render_boxes(boxes)
                        best = min(best, time.perf_counter() - t0)
                    t[mode].append(1000 * best)
            sim.culling.keep = culled
        out[route] = {k: float(np.median(v)) for k, v in t.items()} | {"poses": len(poses)}
    return out


def extraction_alone(scene, images) -> float:
    """Seconds per image of the extraction alone on a run's images in order, each searched
    in the windows predicted from the previous one, as the loop does."""
    from vs_mujoco.servo.loop import next_windows

    colors = [t.color for t in scene.targets]
    win, prev = None, None
    t0 = time.perf_counter()
    for img in images:
        dets = detect_targets(img, scene.targets, windows=win)
        win = next_windows(prev, dets, img.shape, colors)
        prev = dets
    return (time.perf_counter() - t0) / len(images)


def video_cost(scene, frames: int, tmp: Path) -> dict:
    """The loop's frames per second while the run's video is written (as ``run`` does)."""
    from vs_mujoco.outputs.run_folder import RunVideoObserver

    kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
    views = resolve_views(scene, kin)
    scene = dataclasses.replace(scene, controller=dataclasses.replace(
        scene.controller, time_limit=frames / scene.controller.camera_rate_hz))
    tmp.mkdir(parents=True, exist_ok=True)
    with Simulation(scene) as sim:
        t0 = time.perf_counter()
        result = run_pipeline(scene, kin=kin, views=views, sim=sim,
                              observer=RunVideoObserver(scene, tmp / "video.mp4", False))
        total = time.perf_counter() - t0
    res = result.loop
    if res is None:
        raise SystemExit(f"{scene.name}: the loop did not run: {result.record.message}")
    return {"frames": res.frames, "loop_fps": res.frames / res.wall_time_s,
            "fps_including_video_close": res.frames / total}


def sweep_rate(n: int, tmp: Path) -> dict:
    """Scenes per minute of a sweep of n sphere scenes (320 x 240, 2 jobs)."""
    from vs_mujoco.studies.sweep import run_sweep

    t0 = time.perf_counter()
    s = run_sweep("spheres", n, 900, tmp, jobs=2, resolution=(320, 240), progress=False)
    t = time.perf_counter() - t0
    runs = sum(r["scenes"] for r in s["runs"].values())
    return {"scenes": n, "runs": runs, "wall_s": t, "scenes_per_minute": 60 * n / t,
            "runs_per_minute": 60 * runs / t}


def multisample_gain(scene, n: int = 20) -> dict:
    """Render cost and largest centroid error [px], without and with 4x multisampling."""
    kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
    views = resolve_views(scene, kin)
    out = {}
    for ms in (False, True):
        sc = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, multisample=ms))
        errs, times = [], []
        with Simulation(sc) as sim:
            for a in np.linspace(0, 1, n):
                q = (1 - a) * views.q_initial + a * views.q_desired
                sim.set_q(q)
                t0 = time.perf_counter()
                img = sim.render_camera()
                times.append(time.perf_counter() - t0)
                dets = detect_targets(img, sc.targets)
                projs = project_targets(sc.targets, sim.camera_pose())
                for d, p in zip(dets, projs, strict=True):
                    if d.ok:
                        e = p.ellipse.to_pixels(sc.camera.intrinsics)
                        errs.append(np.hypot(d.ellipse_px.xc - e.xc, d.ellipse_px.yc - e.yc))
        out["multisample" if ms else "plain"] = {
            "render_ms": 1000 * float(np.median(times)),
            "centroid_error_px_median": float(np.median(errs)),
            "centroid_error_px_max": float(np.max(errs))}
    return out


def planning_times(name: str, repeats: int) -> dict:
    scene = load_scene(ROOT / "scenes" / f"{name}.toml")
    views = resolve_views(scene)
    model = targets_in_frame(scene.targets, views.T_world_initial)
    prob = planning_problem(scene, model, views)
    ts = []
    for i in range(repeats):
        t0 = time.perf_counter()
        plan = plan_path(views.T_initial_desired, prob, np.random.default_rng(i))
        ts.append(time.perf_counter() - t0)
    return {"median_s": float(np.median(ts)), "p90_s": float(np.percentile(ts, 90)),
            "feasible": plan.feasible, "evaluations": plan.evaluations}


def random_planning(n: int, tmp: Path) -> dict:
    out = {}
    for kind in ("spheres", "circles"):
        ts, feas = [], 0
        for seed in range(n):
            scene = load_scene(random_scene(kind, 1000 + seed, tmp))
            views = resolve_views(scene)
            model = targets_in_frame(scene.targets, views.T_world_initial)
            t0 = time.perf_counter()
            plan = plan_path(views.T_initial_desired, planning_problem(scene, model, views))
            ts.append(time.perf_counter() - t0)
            feas += plan.feasible
        out[kind] = {"n": n, "median_s": float(np.median(ts)),
                     "p90_s": float(np.percentile(ts, 90)), "feasible": feas}
    return out


def render_floor(scene, n: int = 60) -> dict:
    """What the loop cannot go below here, at the scene's resolution (ms, median over n
    joint-space steps between the views, larger than a run's frame to frame): the hand
    camera's render as the loop calls it; with nothing drawn (clearing and reading back the
    frame); the floor plane alone; the targets alone; and, in a one-tile framebuffer with the
    full frame's viewport (an ``"exact"`` window of one tile at the image's bottom-left
    corner), nothing and every target drawn: the part of a windowed call no window removes
    (each drawn geom's vertex work)."""
    import mujoco

    from vs_mujoco.sim.model import ARM_GROUP, VISUAL_GROUP

    kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
    views = resolve_views(scene, kin)
    qs = [(1 - a) * views.q_initial + a * views.q_desired for a in np.linspace(0, 1, n)]
    intr = scene.camera.intrinsics
    out = {}
    with Simulation(scene) as sim:
        m = sim.model
        r = mujoco.Renderer(m, height=intr.height, width=intr.width)
        opt = mujoco.MjvOption()
        opt.geomgroup[ARM_GROUP] = opt.geomgroup[VISUAL_GROUP] = 0
        hidden = 5  # a group the option leaves out
        opt.geomgroup[hidden] = 0
        group0 = m.geom_group.copy()
        plane = m.geom_type == mujoco.mjtGeom.mjGEOM_PLANE
        target = ~plane & (group0 != ARM_GROUP) & (group0 != VISUAL_GROUP)

        def timed(fn) -> float:
            ts = []
            for q in qs:
                sim.set_q(q)
                t0 = time.perf_counter()
                fn()
                ts.append(time.perf_counter() - t0)
            return 1000 * float(np.median(ts))

        def draw():
            r.update_scene(sim.data, camera=sim.camera_id, scene_option=opt)
            return r.render()

        out["loop_render_ms"] = timed(sim.render_camera)
        for name, show in (("nothing_ms", np.zeros_like(plane)), ("floor_only_ms", plane),
                           ("targets_only_ms", target)):
            m.geom_group[:] = np.where(show, group0, hidden)
            out[name] = timed(draw)
        ctx = r._mjr_context
        if r._gl_context:
            r._gl_context.make_current()
        full = mujoco.MjrRect(0, 0, intr.width, intr.height)
        tile = mujoco.MjrRect(0, 0, TILE_PX, TILE_PX)
        buf = np.empty((TILE_PX, TILE_PX, 3), np.uint8)

        def draw_tile():
            r.update_scene(sim.data, camera=sim.camera_id, scene_option=opt)
            mujoco.mjr_render(full, r.scene, ctx)
            mujoco.mjr_readPixels(buf, None, tile, ctx)

        mujoco.mjr_resizeOffscreen(TILE_PX, TILE_PX, ctx)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, ctx)
        for name, show in (("tile_nothing_ms", np.zeros_like(plane)),
                           ("tile_targets_ms", target)):
            m.geom_group[:] = np.where(show, group0, hidden)
            out[name] = timed(draw_tile)
        m.geom_group[:] = group0
        r.close()
    return out


def tessellation_cost(scene, run_q, slices=(16, 32, 64), n: int = 30, rounds: int = 3
                      ) -> dict:
    """The full-frame render (ms, median over ``n`` of a run's joint positions ``run_q``) with
    the spheres tessellated as the scene's model has them and with each count of
    ``slices`` (stacks half as many), ``rounds`` rounds in alternating order, the least
    kept: what a tessellation chosen per sphere and per frame could save at most (16
    slices: far coarser than any image the loop sees needs); and, over all of ``run_q``,
    each sphere's median image semi-axis [px] (the analytic projection), the slices that
    meet the outline bound for it (``model.sphere_tessellation``) and the share of the
    scene's triangles they would draw."""
    import mujoco

    from vs_mujoco.geometry.targets import project_targets
    from vs_mujoco.sim.model import sphere_tessellation

    kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
    qs = run_q[np.linspace(0, len(run_q) - 1, n).astype(int)]
    intr = scene.camera.intrinsics
    spheres = [t for t in scene.targets if t.kind == "sphere"]
    axes = np.array([[p.ellipse.to_pixels(intr).semi_axes[0]
                      for p in project_targets(spheres, kin.camera_pose(q))] for q in run_q])
    median_px = np.median(axes, axis=0)
    need = [sphere_tessellation(float(r))[0] for r in median_px]
    with Simulation(scene) as sim:
        m = sim.model
        own = int(m.vis.quality.numslices)
        counts = [own, *(k for k in slices if k != own)]
        best = dict.fromkeys(counts, float("inf"))
        for k in range(rounds):
            for ns in (counts if k % 2 == 0 else counts[::-1]):
                m.vis.quality.numslices, m.vis.quality.numstacks = ns, ns // 2
                r = mujoco.Renderer(m, height=intr.height, width=intr.width)  # lists built now
                ts = []
                for q in qs:
                    sim.set_q(q)
                    t0 = time.perf_counter()
                    r.update_scene(sim.data, camera=sim.camera_id)
                    r.render()
                    ts.append(time.perf_counter() - t0)
                r.close()
                best[ns] = min(best[ns], 1000 * float(np.median(ts)))
        m.vis.quality.numslices, m.vis.quality.numstacks = own, own // 2
    return {"scene_slices": own, "render_ms_by_slices": {str(k): v for k, v in best.items()},
            "median_semi_axis_px": median_px.tolist(), "slices_needed": need,
            "triangle_share": float(np.sum(np.square(need)) / (len(need) * own**2))}


def vvs_cost(name: str) -> dict:
    scene = load_scene(ROOT / "scenes" / f"{name}.toml")
    kin = Kinematics(scene.camera.T_hand_camera, scene.robot)
    views = resolve_views(scene, kin)
    with Simulation(scene) as sim:
        t0 = time.perf_counter()
        rep = estimate_scene(scene, sim, views)
        t = time.perf_counter() - t0
    runs = rep.estimate.runs
    return {"total_s_with_render": t, "starts": len(runs),
            "iterations_best": rep.estimate.best.iterations,
            "iterations_median": float(np.median([r.iterations for r in runs]))}


def markdown(res: dict) -> str:
    """The loop's table: one column per scene, resolution and route; ms per frame."""
    cols = [(key, r, v) for key, e in res["loop"].items() for r, v in e["by_route"].items()]
    md = ["| ms per frame | " + " | ".join(f"{k} [{r}]" for k, r, _ in cols) + " |",
          "|---|" + "---|" * len(cols)]
    for k in cols[0][2]["stage_ms"]:
        md.append(f"| {k} | " + " | ".join(f"{v['stage_ms'][k]:.2f}" for *_, v in cols) + " |")
    md.append("| full render alone | " + " | ".join(
        f"{res['loop'][k]['full_render_ms']:.2f}" for k, *_ in cols) + " |")
    md.append("| whole loop (frames/s) | " + " | ".join(f"{v['loop_fps']:.1f}"
                                                      for *_, v in cols) + " |")
    md.append("| loop / full render alone | " + " | ".join(f"{v['loop_over_render']:.2f}"
                                                          for *_, v in cols) + " |")
    md.append("| the rest of the loop / its budget | " + " | ".join(
        f"{v['rest_ms']:.2f} / {v['budget_ms']:.2f}" for *_, v in cols) + " |")
    return "\n".join(md) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--random", type=int, default=10)
    ap.add_argument("--sweep", type=int, default=12, help="sphere scenes of the sweep timing "
                    "(0: skip)")
    ap.add_argument("--loop-only", action="store_true", help="skip multisampling, planning "
                    "and VVS")
    ap.add_argument("--routes", default="exact,frustum,full", help="the windowed-render "
                    "routes the loop is timed with (camera.render_window), comma-separated")
    ap.add_argument("--rounds", type=int, default=2, help="loop runs per route, the routes "
                    "interleaved")
    ap.add_argument("--out", default="out/bench")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    base = load_scene(ROOT / "scenes" / "three_spheres.toml")
    with Simulation(base) as sim:
        gl = sim.renderer_strings()
    res = {"machine": f"{platform.machine()}, {platform.processor() or '?'}, "
                      f"{__import__('os').cpu_count()} CPUs, {gl['vendor']} {gl['renderer']}",
           "renderer": gl, "load_average_at_start": list(__import__("os").getloadavg())}
    print(f"machine: {res['machine']}; load average {res['load_average_at_start']}")
    res["loop"] = {}
    routes = tuple(a.routes.split(","))
    windowed_routes = [r for r in routes if r != "full"]
    for name in ("three_spheres", "two_circles"):
        sc = base if name == "three_spheres" else load_scene(ROOT / "scenes" / f"{name}.toml")
        for w, h in ((800, 600), (640, 480)):
            scene = scaled(sc, w, h)
            # two_circles to its end (its plan's execution check needs the scene's time limit)
            frames = a.frames if name == "three_spheres" else 0
            runs: dict[str, list[dict]] = {r: [] for r in routes}
            for k in range(a.rounds):  # the routes interleaved, their order alternating
                for r in (routes if k % 2 == 0 else routes[::-1]):
                    runs[r].append(loop_cost(scene, frames, r))
            qs = runs[routes[0]][0]["q"]
            if name == "three_spheres" and (w, h) == (800, 600):
                run_q = qs
            entry = render_alone(scene, qs, windowed_routes)
            entry["by_route"] = {r: loop_summary(v, entry["full_render_ms"])
                                 for r, v in runs.items()}
            for r, v in entry["by_route"].items():
                v.update(loop_budget(entry, r, v))
            key = f"{w}x{h}" if name == "three_spheres" else f"{name} {w}x{h}"
            res["loop"][key] = entry
            print(f"{name} {w}x{h}: full render alone {entry['full_render_ms']:.2f} ms, "
                  + ", ".join(f"{r} render alone {entry[f'{r}_render_ms']:.2f} ms "
                              f"({100 * entry[f'{r}_share_of_pixels']:.0f} % of the pixels)"
                              for r in windowed_routes)
                  + f"; extraction alone {entry['extraction_only_ms']:.2f} ms")
            for r, v in entry["by_route"].items():
                print(f"  loop [{r}]: {v['loop_fps']:.1f} frames/s (rounds "
                      + ", ".join(f"{x:.1f}" for x in v["loop_fps_rounds"])
                      + f"), loop/full render {v['loop_over_render']:.2f}; per stage "
                      + ", ".join(f"{k} {x:.2f}" for k, x in v["stage_ms"].items())
                      + f" ms; renders {v['loop_render_kinds']}; {v['status']}")
                print(f"    the rest of the loop {v['rest_ms']:.2f} ms against "
                      f"{v['budget_ms']:.2f} ms (the full render alone less this route's "
                      "render alone: what a loop of at most one full render leaves it)")
    for route in windowed_routes:
        rc = res.setdefault("render_cost", {})[route] = render_cost_fit(
            scaled(base, 800, 600), route)
        print(f"render cost [{route}], 800x600, {rc['samples']} boxes: {rc['fixed_ms']:.2f} ms "
              f"+ {rc['ns_per_px']:.1f} ns per px + {rc['ms_per_geom']:.2f} ms per target "
              f"geom (rms residual {rc['residual_ms_rms']:.2f} ms): a call costs "
              f"{rc['call_cost_px']:.0f} px, a geom {rc['geom_cost_px']:.0f} px (the model "
              f"uses {rc['used']['call_px']:.0f} and {rc['used']['geom_px']:.0f})")
    res["culling"] = culling_gain(scaled(base, 800, 600))
    for route, v in res["culling"].items():
        print(f"geom culling [{route}], 800x600, one box per target, {v['poses']} poses: "
              f"{v['culled']:.2f} ms a frame, {v['every_geom']:.2f} ms with every geom drawn")
    res["floor"] = render_floor(scaled(base, 800, 600))
    f = res["floor"]
    print(f"render 800x600, 60 poses between the views: as in the loop "
          f"{f['loop_render_ms']:.2f} ms; nothing drawn {f['nothing_ms']:.2f}, the floor alone "
          f"{f['floor_only_ms']:.2f}, the targets alone {f['targets_only_ms']:.2f} ms; in a "
          f"one-tile framebuffer nothing {f['tile_nothing_ms']:.2f}, the targets "
          f"{f['tile_targets_ms']:.2f} ms")
    res["tessellation"] = t = tessellation_cost(scaled(base, 800, 600), run_q)
    print(f"render 800x600 by sphere tessellation (slices: ms, the scene's "
          f"{t['scene_slices']} first): " + ", ".join(
              f"{k}: {v:.2f}" for k, v in t["render_ms_by_slices"].items())
          + "; the loop's sphere images (median semi-axes "
          + ", ".join(f"{r:.0f}" for r in t["median_semi_axis_px"]) + " px) need "
          + ", ".join(str(k) for k in t["slices_needed"])
          + f" slices, {100 * t['triangle_share']:.0f} % of the scene's triangles")
    v = video_cost(scaled(base, 800, 600), a.frames, out / "video")
    res["loop"]["800x600"]["with_video_fps"] = v["loop_fps"]  # the scene's own route
    print(f"loop 800x600 with the video written: {v['loop_fps']:.1f} frames/s "
          f"({v['fps_including_video_close']:.1f} over the whole run_pipeline call: "
          "estimation, planning and the encoding's last frames included)")
    if a.sweep:
        import tempfile

        with tempfile.TemporaryDirectory(prefix="vs-mujoco-bench-") as tmp:
            res["sweep"] = sweep_rate(a.sweep, Path(tmp) / "sweep")
        sw = res["sweep"]
        print(f"sweep: {sw['scenes_per_minute']:.1f} scenes per minute, "
              f"{sw['runs_per_minute']:.1f} runs per minute ({a.sweep} sphere scenes, "
              f"{sw['runs']} runs, 320 x 240, 2 jobs, {sw['wall_s']:.0f} s)")
    if a.loop_only:
        (out / "benchmark.json").write_text(json.dumps(res, indent=2) + "\n")
        (out / "benchmark.md").write_text(markdown(res))
        print(f"wrote {out}/benchmark.json, benchmark.md")
        return
    res["multisample"] = multisample_gain(base)
    for k, v in res["multisample"].items():
        print(f"render {k}: {v['render_ms']:.1f} ms, centroid error median "
              f"{v['centroid_error_px_median']:.3f} px, max {v['centroid_error_px_max']:.3f} px")
    res["planning"] = {n: planning_times(n, a.repeats) for n in ("two_circles", "three_spheres")}
    for n, v in res["planning"].items():
        print(f"plan {n}: median {v['median_s']:.3f} s, p90 {v['p90_s']:.3f} s "
              f"({v['evaluations']} evaluations, feasible {v['feasible']})")
    res["planning_random"] = random_planning(a.random, out / "scenes")
    for k, v in res["planning_random"].items():
        print(f"plan random {k} ({v['n']}): median {v['median_s']:.3f} s, p90 {v['p90_s']:.3f} s,"
              f" feasible {v['feasible']}/{v['n']}")
    res["vvs"] = {n: vvs_cost(n) for n in ("two_circles", "three_spheres")}
    for n, v in res["vvs"].items():
        print(f"vvs {n}: {v['total_s_with_render']:.2f} s for {v['starts']} starts (with the "
              f"desired render), best {v['iterations_best']} iterations")
    (out / "benchmark.json").write_text(json.dumps(res, indent=2) + "\n")
    (out / "benchmark.md").write_text(markdown(res))
    print(f"wrote {out}/benchmark.json, benchmark.md")


if __name__ == "__main__":
    main()
