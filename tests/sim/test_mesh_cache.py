"""The visual-mesh cache verifies itself: a corrupt, missing or garbled entry is converted
again with one warning; without a converter the external view falls back to the collision
meshes; a kill during the conversion leaves no half cache."""

import hashlib
import json
import shutil
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
from conftest import ROOT, render_external_view

from vs_mujoco.sim import meshes


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    """One real conversion (trimesh, pycollada), kept as the reference cache folder."""
    folder = tmp_path_factory.mktemp("pristine")
    meshes.convert_visual_meshes(folder)
    return folder


@pytest.fixture
def cache(pristine, tmp_path, monkeypatch):
    """A cache holding a copy of the pristine conversion; conversions (counted in
    ``calls``) copy the pristine folder, as a real one would write it."""
    monkeypatch.setenv("VS_MUJOCO_CACHE", str(tmp_path / "cache"))
    folder = meshes.cache_folder()
    shutil.copytree(pristine, folder)
    calls = []

    def convert(dest, *_):
        calls.append(dest)
        shutil.copytree(pristine, dest, dirs_exist_ok=True)
        return meshes.read_cache(Path(dest))

    monkeypatch.setattr(meshes, "convert_visual_meshes", convert)
    meshes.visual_parts.cache_clear()
    yield folder, calls
    meshes.visual_parts.cache_clear()


def _parts_and_warnings():
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        parts = meshes.visual_parts()
    return parts, [str(x.message) for x in w if "vs_mujoco" in str(x.message)]


def _same_as(folder, pristine):
    return all((folder / p.name).read_bytes() == p.read_bytes() for p in pristine.iterdir())


def test_an_intact_cache_is_read_without_a_conversion(cache, pristine):
    folder, calls = cache
    parts, msgs = _parts_and_warnings()
    assert parts is not None and not calls and not msgs
    assert {p.file.parent for p in parts} == {folder}


@pytest.mark.parametrize("damage", ["garbage", "missing", "manifest"])
def test_a_damaged_cache_is_converted_again_with_one_warning(cache, pristine, damage):
    """Three OBJ files overwritten with garbage, one deleted, or a garbled manifest: the
    cache is converted again (once), with one one-line warning naming the damage."""
    folder, calls = cache
    objs = sorted(folder.glob("*.obj"))
    if damage == "garbage":
        for p in objs[:3]:
            p.write_bytes(b"\x00garbage\x17" * 7)
    elif damage == "missing":
        objs[0].unlink()
    else:
        (folder / "manifest.json").write_text('{"format": 3, "parts": [')
    parts, msgs = _parts_and_warnings()
    assert parts is not None and len(calls) == 1
    assert len(msgs) == 1 and "\n" not in msgs[0] and "was damaged" in msgs[0], msgs
    assert {"garbage": objs[0].name, "missing": "FileNotFoundError",
            "manifest": "manifest.json is unreadable"}[damage] in msgs[0]
    assert _same_as(folder, pristine)
    assert [p.name for p in folder.parent.iterdir()] == [folder.name]  # nothing left beside


def test_a_damaged_cache_without_a_converter_falls_back_to_the_collision_meshes(
        cache, quick_sim, monkeypatch):
    """The rebuild cannot run (trimesh missing): one warning that names the damage and the
    fix, and the external view draws the collision meshes."""
    sim, scene = quick_sim
    folder, _ = cache
    next(folder.glob("*.obj")).write_bytes(b"not a mesh")

    def no_trimesh(dest, *_):
        raise ImportError("No module named 'trimesh'")

    monkeypatch.setattr(meshes, "convert_visual_meshes", no_trimesh)
    view, img, warned = render_external_view(scene, sim.data.qpos)
    msgs = [m for m in warned if "visual meshes" in m]
    assert len(msgs) == 1 and "damaged" in msgs[0] and "pip install trimesh" in msgs[0], msgs
    assert not view.visual and img.shape == (120, 160, 3)


def test_meshes_mujoco_cannot_load_fall_back_to_the_collision_meshes(cache, quick_sim):
    """A cache whose checksums agree with files MuJoCo cannot load (the fault of the
    original report: "at least 4 vertices required"): the view warns once and draws the
    collision meshes, and a run's video can go on."""
    sim, scene = quick_sim
    folder, _ = cache
    manifest = json.loads((folder / "manifest.json").read_text())
    bad = folder / manifest["parts"][0]["file"]
    bad.write_text("v 0 0 0\nv 1 0 0\nf 1 2 1\n")
    manifest["parts"][0]["sha256"] = hashlib.sha256(bad.read_bytes()).hexdigest()
    (folder / "manifest.json").write_text(json.dumps(manifest))
    view, img, warned = render_external_view(scene, sim.data.qpos)
    msgs = [m for m in warned if "cannot load" in m]
    assert len(msgs) == 1 and "collision meshes" in msgs[0], warned
    assert not view.visual and img.shape == (120, 160, 3)


def test_a_kill_during_the_conversion_leaves_no_half_cache(pristine, tmp_path, monkeypatch):
    """A process killed (SIGKILL) half-way through converting leaves no cache folder, only
    its temporary folder; the next conversion installs a whole cache and removes the stale
    temporary folder."""
    env_cache = tmp_path / "cache"
    code = (
        "import os, signal\n"
        "from pathlib import Path\n"
        "import vs_mujoco.sim.meshes as m\n"
        "def convert(dest, *_):\n"
        "    (Path(dest) / '00_panda_link0_0.obj').write_text('v 0 0 0\\n')\n"
        "    os.kill(os.getpid(), signal.SIGKILL)\n"
        "m.convert_visual_meshes = convert\n"
        "m.visual_parts()\n")
    import os

    env = {**os.environ, "VS_MUJOCO_CACHE": str(env_cache), "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, timeout=120)
    assert p.returncode == -signal.SIGKILL, p.stderr.decode()
    monkeypatch.setenv("VS_MUJOCO_CACHE", str(env_cache))
    folder = meshes.cache_folder()
    assert not folder.exists()
    left = [q for q in env_cache.iterdir() if q.name.startswith(folder.name + ".tmp")]
    assert len(left) == 1

    def convert(dest, *_):
        shutil.copytree(pristine, dest, dirs_exist_ok=True)
        return meshes.read_cache(Path(dest))

    monkeypatch.setattr(meshes, "convert_visual_meshes", convert)
    monkeypatch.setattr(meshes, "STALE_TMP_S", 0.0)
    meshes.visual_parts.cache_clear()
    try:
        assert meshes.visual_parts() is not None
    finally:
        meshes.visual_parts.cache_clear()
    assert [q.name for q in env_cache.iterdir()] == [folder.name]
    assert _same_as(folder, pristine)
