"""Mutation score of the geometry and control core, module by module (mutmut 3).

For one core module, mutmut copies the package into ``mutants/<module>/``, makes every small
change it knows to that module (an operator, a constant, a comparison, a dropped argument:
one "mutant" each), and runs, for each mutant, the tests of the module's selection below that
call the mutated function, stopping at the first failure. A mutant is *killed* when a test
fails, *timed out* when the tests run past mutmut's limit (15 x their clean time), and
*survived* when every test passes: a change of the code that no test sees. The score is
(killed + timed out) / mutants; "no tests" (no selected test calls the function) and
"suspicious" mutants count as not killed.

Usage (from the repository root, ``pip install -e ".[dev,mutation]"``)::

    python scripts/mutation_score.py projection          # one module
    python scripts/mutation_score.py --all               # every core module, then a table
    python scripts/mutation_score.py projection --survivors   # the survivors' diffs
    python scripts/mutation_score.py projection --mutmut results   # any mutmut command

Results are cached in ``mutants/<module>/``: a second run retests only the mutants of
functions whose code or tests changed, and those not yet tested (``--minutes`` interrupts a
long run, keeping what it found); ``--fresh`` discards them. ``--jobs`` is the
number of mutants tested at once (default 1).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MUTANTS = Path("mutants")


@dataclass(frozen=True)
class Module:
    """A core module (its path from the repository root) and the tests run on its mutants
    (pytest arguments: files, node ids, ``--deselect``)."""

    path: str
    tests: tuple[str, ...]


_CONSTRAINT_TESTS = ("tests/planning/test_constraints.py",
                     "tests/planning/test_constraint_margins.py")

MODULES: dict[str, Module] = {
    "projection": Module("vs_mujoco/geometry/projection.py", (
        "tests/geometry/test_projection.py", "tests/geometry/test_ellipse_outline.py",
        "tests/geometry/test_circle_depths.py")),
    # without the two end-to-end runs of the pipeline: they render in forked workers, where
    # EGL hangs (every mutant they cover timed out)
    "features": Module("vs_mujoco/geometry/features.py", (
        "tests/geometry/test_features.py", "tests/geometry/test_feature_layout.py",
        "-k", "not run_end_to_end")),
    "frames": Module("vs_mujoco/geometry/frames.py", (
        "tests/geometry/test_frames.py", "tests/geometry/test_frames_small_angles.py")),
    "control": Module("vs_mujoco/servo/control.py", (
        "tests/servo/test_control.py", "tests/servo/test_control_limits.py",
        "tests/servo/test_control_laws.py", "tests/servo/test_control_scaling.py")),
    "constraint": Module("vs_mujoco/planning/constraint.py", _CONSTRAINT_TESTS),
    "depth": Module("vs_mujoco/planning/depth.py", _CONSTRAINT_TESTS),
    "fov": Module("vs_mujoco/planning/fov.py",
                  (*_CONSTRAINT_TESTS, "tests/planning/test_fov_borders.py")),
    "obstacle": Module("vs_mujoco/planning/obstacle.py", _CONSTRAINT_TESTS),
    "occlusion": Module("vs_mujoco/planning/occlusion.py", _CONSTRAINT_TESTS),
    "reach": Module("vs_mujoco/planning/reach.py", _CONSTRAINT_TESTS),
    "separation": Module("vs_mujoco/planning/separation.py", _CONSTRAINT_TESTS),
    # the time law and the reference without the simulated runs (EGL in forked workers)
    "trajectory": Module("vs_mujoco/planning/trajectory.py", (
        "tests/planning/test_trajectory.py", "-k", "time_law or tracker or reference_twists")),
}

COUNTED = ("killed", "survived", "timeout", "no_tests", "suspicious")


def _run_mutmut_in_process(name: str, args: list[str], jobs: int) -> None:
    """Run the mutmut command ``args`` with the settings of pyproject.toml's [tool.mutmut],
    narrowed to module ``name``: only its file mutated, its tests, its folder."""
    from mutmut import configuration

    cfg = configuration.config()
    module = MODULES[name]
    cfg.only_mutate = [module.path]
    cfg.pytest_add_cli_args_test_selection = [t for t in module.tests
                                              if not t.startswith("tests/") or (ROOT / t).exists()]
    cfg.mutants_dir = MUTANTS / name
    cfg.resolved_mutated_source_paths = [(ROOT / cfg.mutants_dir / p).resolve()
                                         for p in cfg.source_paths]
    cfg.log_file_path = str(cfg.mutants_dir / "mutmut-debug.log")
    from mutmut.__main__ import cli

    if args and args[0] == "run":
        args = [args[0], "--max-children", str(jobs), *args[1:]]
    cli.main(args, prog_name="mutmut", standalone_mode=True)


def mutmut(name: str, args: list[str], jobs: int = 1, quiet: bool = False,
           minutes: float | None = None) -> int:
    """Run mutmut command ``args`` for module ``name`` in a child process (mutmut forks and
    exits); returns its exit status. After ``minutes``, the run is interrupted (as Ctrl-C:
    mutmut keeps the results so far; run again to go on)."""
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL") or "egl",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    cmd = [sys.executable, str(Path(__file__).resolve()), "--in-process", name,
           "--jobs", str(jobs), "--mutmut", *args]
    out = subprocess.DEVNULL if quiet else None
    with subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=out) as p:
        try:
            return p.wait(timeout=None if minutes is None else 60.0 * minutes)
        except subprocess.TimeoutExpired:
            print(f"\n{name}: interrupted after {minutes} min", file=sys.stderr)
            p.send_signal(signal.SIGINT)
            try:
                return p.wait(timeout=120)
            except subprocess.TimeoutExpired:
                p.kill()
                return p.wait()


def counts(name: str) -> dict[str, int]:
    """Mutants of module ``name`` by result, from mutmut's export-cicd-stats."""
    path = ROOT / MUTANTS / name / "mutmut-cicd-stats.json"
    path.unlink(missing_ok=True)  # never a stale count: mutmut writes it afresh or not at all
    mutmut(name, ["export-cicd-stats"], quiet=True)
    meta = ROOT / MUTANTS / name / (MODULES[name].path + ".meta")
    if not path.exists() and meta.exists() and not json.loads(meta.read_text())["exit_code_by_key"]:
        return dict.fromkeys((*COUNTED, "mutants", "not_checked"), 0)  # nothing to mutate
    if not path.exists():
        raise SystemExit(f"{path} missing: the mutmut run of {name} did not finish or its "
                         f"results are unreadable; run it again with --fresh")
    stats = json.loads(path.read_text())
    c = {k: int(stats.get(k, 0)) for k in COUNTED}
    c["mutants"] = int(stats["total"]) - int(stats.get("skipped", 0))
    c["not_checked"] = c["mutants"] - sum(c[k] for k in COUNTED)
    return c


def score(c: dict[str, int]) -> str:
    """(killed + timed out) / mutants, in %; "-" without mutants."""
    if not c["mutants"]:
        return "-"
    return f"{100.0 * (c['killed'] + c['timeout']) / c['mutants']:.1f} %"


HEADER = ("module", "mutants", "killed", "survived", "timeout", "no tests", "score")


def row(name: str, c: dict[str, int]) -> str:
    cells = (name, c["mutants"], c["killed"], c["survived"], c["timeout"], c["no_tests"],
             score(c))
    return "| " + " | ".join(str(x) for x in cells) + " |"


def run_module(name: str, jobs: int, fresh: bool, minutes: float | None) -> dict[str, int]:
    """Run mutmut on module ``name`` (for at most ``minutes``), print and return its counts."""
    if fresh:
        shutil.rmtree(ROOT / MUTANTS / name, ignore_errors=True)
    status = mutmut(name, ["run"], jobs=jobs, minutes=minutes)
    if status != 0:
        print(f"mutmut run of {name} ended with status {status}", file=sys.stderr)
    c = counts(name)
    print(f"{name}: {c['mutants']} mutants, {c['killed']} killed, {c['survived']} survived, "
          f"{c['timeout']} timed out, {c['no_tests']} without tests, "
          f"{c['suspicious']} suspicious, {c['not_checked']} not checked; "
          f"score {score(c)}")
    return c


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("module", nargs="?", choices=sorted(MODULES))
    p.add_argument("--all", action="store_true", help="every core module in turn, then a table")
    p.add_argument("--jobs", type=int, default=1, help="mutants tested at once (default 1)")
    p.add_argument("--fresh", action="store_true", help="discard the module's cached results")
    p.add_argument("--minutes", type=float, default=None,
                   help="interrupt a module's run after this long (its results so far are "
                        "kept: run again to go on)")
    p.add_argument("--survivors", action="store_true", help="print the surviving mutants' diffs")
    p.add_argument("--table", action="store_true",
                   help="print the table of the cached results without running")
    p.add_argument("--mutmut", nargs=argparse.REMAINDER, help="a mutmut command for the module")
    p.add_argument("--in-process", metavar="MODULE", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.in_process:
        _run_mutmut_in_process(a.in_process, a.mutmut or [], a.jobs)
        return 0
    names = sorted(MODULES) if a.all or (a.table and not a.module) else [a.module]
    if names == [None]:
        p.error("name a module or pass --all")
    if a.mutmut is not None:
        return mutmut(names[0], a.mutmut, jobs=a.jobs)
    if a.survivors:
        return survivors(names[0])
    if a.table and not a.module:  # the modules measured so far
        for n in [n for n in names if not (ROOT / MUTANTS / n).is_dir()]:
            print(f"{n}: not measured yet (python scripts/mutation_score.py {n})",
                  file=sys.stderr)
            names.remove(n)
    results = {n: counts(n) if a.table else run_module(n, a.jobs, a.fresh, a.minutes)
               for n in names}
    print("\n" + "| " + " | ".join(HEADER) + " |")
    print("|" + "---|" * len(HEADER))
    for n, c in results.items():
        print(row(n, c))
    if len(results) > 1:
        total = {k: sum(c[k] for c in results.values()) for k in (*COUNTED, "mutants")}
        print(row("all", total))
    return 0


def survivors(name: str) -> int:
    """Print the diff of every mutant of ``name`` that survived or had no test."""
    env = dict(os.environ,
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    cmd = [sys.executable, str(Path(__file__).resolve()), "--in-process", name, "--mutmut",
           "results"]
    listing = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                             check=False).stdout
    for line in listing.splitlines():
        key, _, status = line.strip().rpartition(": ")
        if status in ("survived", "no tests", "suspicious"):
            mutmut(name, ["show", key])
    return 0


if __name__ == "__main__":
    sys.exit(main())
