"""An arm's visual meshes, converted once from example-robot-data's COLLADA files.

MuJoCo cannot load COLLADA (``.dae``), the format of the URDF's visual meshes, so the arm
is simulated and seen by the hand camera with its collision STLs. For the external view
(video, ``vs-mujoco render``) :func:`visual_parts` converts each link's visual mesh with
trimesh (and pycollada) into one OBJ per material colour, in the link's frame (the URDF's
visual origin applied), its duplicate vertices merged and its faces decimated to
:data:`FACE_FRACTION` of their number (fast-simplification's quadric decimation, through
trimesh; skipped if that package is missing), and caches them outside the repository, in
``$VS_MUJOCO_CACHE`` or ``$XDG_CACHE_HOME/vs_mujoco`` (default ``~/.cache/vs_mujoco``), in a
folder named after the robot, the installed example-robot-data version and :data:`FORMAT`.
The cache is written to a temporary folder and renamed into place, so concurrent runs (a
sweep's workers) never see half of it, and a kill during the conversion leaves no half cache.

The cache verifies itself: its manifest holds each file's SHA-256, checked on the first use
in a process (:func:`read_cache`); a file changed, missing or unreadable, or a garbled
manifest, has the whole cache converted again with one warning. Where the conversion cannot
run (trimesh or pycollada missing, an unreadable file, a cache that cannot be written)
:func:`visual_parts` returns None with a one-line warning, and the external view draws the
collision meshes.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata
import json
import os
import shutil
import tempfile
import time
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vs_mujoco.exceptions import DependencyError
from vs_mujoco.scene.robots import DEFAULT_ROBOT, RobotDescription
from vs_mujoco.sim.robot import urdf_text

if TYPE_CHECKING:
    import trimesh

__all__ = ["FACE_FRACTION", "FORMAT", "VisualPart", "cache_folder", "cache_root",
           "convert_visual_meshes", "read_cache", "urdf_visuals", "visual_parts"]

#: version of the cache's layout; bump when the conversion changes (3: each file's checksum)
FORMAT = 3
#: a temporary conversion folder older than this [s] is a killed conversion's
STALE_TMP_S = 600.0
#: the fraction of each part's faces kept: the external view then renders several times
#: faster (on a software renderer) and looks the same at its size
FACE_FRACTION = 0.25
#: parts with fewer faces than this are not decimated
MIN_DECIMATED_FACES = 200
_MANIFEST = "manifest.json"


@dataclass(frozen=True)
class VisualPart:
    """One colour of one link's visual mesh.

    Attributes:
        link: the URDF link (a MuJoCo body of the same name).
        file: the OBJ file, vertices in the link's frame [m].
        rgba: the material's diffuse colour, each channel in [0, 1].
    """

    link: str
    file: Path
    rgba: tuple[float, float, float, float]


def cache_root() -> Path:
    """Where converted meshes are kept (``$VS_MUJOCO_CACHE``, else the XDG cache folder)."""
    env = os.environ.get("VS_MUJOCO_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "vs_mujoco"


def urdf_visuals(robot: RobotDescription = DEFAULT_ROBOT) -> list[tuple[str, Path, np.ndarray]]:
    """Every ``<visual>`` mesh of the arm's URDF: (link, mesh file, T_link_visual (4, 4))."""
    from scipy.spatial.transform import Rotation

    out = []
    for link in ET.fromstring(urdf_text(robot)).iter("link"):
        for vis in link.findall("visual"):
            mesh = vis.find("geometry/mesh")
            if mesh is None:
                continue
            T = np.eye(4)
            origin = vis.find("origin")
            if origin is not None:
                xyz = [float(v) for v in origin.get("xyz", "0 0 0").split()]
                rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
                # URDF rpy: fixed axes x, y, z (R = Rz(yaw) Ry(pitch) Rx(roll))
                T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
                T[:3, 3] = xyz
            out.append((link.get("name", ""), Path(mesh.get("filename", "")), T))
    return out


def cache_folder(robot: RobotDescription = DEFAULT_ROBOT) -> Path:
    """The folder of the converted meshes in :func:`cache_root`, named after the robot, the
    installed example-robot-data version and :data:`FORMAT`."""
    erd = importlib.metadata.version("example-robot-data")
    return cache_root() / f"{robot.name}_visual-erd{erd}-f{FORMAT}"


def convert_visual_meshes(dest: Path, robot: RobotDescription = DEFAULT_ROBOT
                          ) -> list[VisualPart]:
    """Convert the URDF's visual meshes into ``dest`` (OBJ files and a manifest), now.

    Raises:
        ImportError: trimesh or pycollada is not installed.
        DependencyError: a visual mesh file of example-robot-data holds no mesh.
        OSError, ValueError: trimesh cannot read or write a mesh.
    """
    import trimesh

    parts = []
    manifest = []
    for k, (link, src, T) in enumerate(urdf_visuals(robot)):
        scene: Any = trimesh.load(str(src), force="scene")
        by_colour: dict[tuple[int, ...], list] = {}
        for m in scene.dump():  # meshes with the file's node transforms applied
            colour = tuple(int(c) for c in np.asarray(m.visual.material.main_color)[:4]) \
                if hasattr(m.visual, "material") else (200, 200, 200, 255)
            by_colour.setdefault(colour, []).append(m)
        for j, (colour, meshes) in enumerate(sorted(by_colour.items())):
            mesh: Any = trimesh.util.concatenate(meshes)
            mesh.merge_vertices()
            mesh = _decimate(mesh)
            mesh.apply_transform(T)
            name = f"{k:02d}_{link}_{j}.obj"
            mesh.export(str(dest / name), file_type="obj", include_color=False,
                        include_texture=False, include_normals=True)
            rgba = tuple(c / 255.0 for c in colour)
            manifest.append({"link": link, "file": name, "rgba": rgba, "source": src.name,
                             "sha256": _sha256(dest / name)})
            parts.append(VisualPart(link, dest / name, rgba))  # type: ignore[arg-type]
        if not by_colour:
            raise DependencyError(
                f"{src} (a visual mesh of link {link!r}) holds no mesh; the example-robot-data "
                "installation is damaged: reinstall it with: pip install --force-reinstall "
                "example-robot-data")
    (dest / _MANIFEST).write_text(json.dumps({"format": FORMAT, "parts": manifest}, indent=1))
    return parts


def _decimate(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The mesh with :data:`FACE_FRACTION` of its faces (unchanged if small, or if
    fast-simplification is not installed)."""
    if len(mesh.faces) < MIN_DECIMATED_FACES:
        return mesh
    try:
        import fast_simplification  # noqa: F401  (what trimesh's decimation runs on)
    except ImportError:
        return mesh
    return mesh.simplify_quadric_decimation(face_count=int(len(mesh.faces) * FACE_FRACTION))


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def read_cache(folder: Path) -> list[VisualPart]:
    """The parts of a cache folder, each file checked against its manifest entry (its size
    and SHA-256).

    Raises:
        ValueError: the manifest is unreadable, of another :data:`FORMAT`, or a file's
            checksum differs from it (the message says which).
        OSError: the manifest or a listed mesh file is missing or unreadable.
    """
    try:
        data = json.loads((folder / _MANIFEST).read_text())
        if not isinstance(data, dict):
            raise ValueError("not a JSON object")
    except ValueError as e:
        raise ValueError(f"{_MANIFEST} is unreadable ({e})") from None
    if data.get("format") != FORMAT:
        raise ValueError(f"{_MANIFEST}: [format] is {data.get('format')!r}, this version of "
                         f"vs_mujoco writes {FORMAT}")
    try:
        parts = [(VisualPart(p["link"], folder / p["file"], tuple(p["rgba"])), p["sha256"])
                 for p in data["parts"]]
    except (KeyError, TypeError) as e:
        raise ValueError(f"{_MANIFEST} lacks a part's {e}") from None
    for part, digest in parts:
        if _sha256(part.file) != digest:
            raise ValueError(f"{part.file.name} differs from its checksum")
    return [part for part, _ in parts]


def _install(folder: Path, replace: bool, robot: RobotDescription) -> tuple[VisualPart, ...]:
    """Convert the meshes into a temporary sibling of ``folder`` and rename it into place
    (``replace``: over a damaged ``folder``, moved aside and removed first). A kill during
    the conversion leaves only the temporary folder (removed by a later conversion); a
    concurrent process that installed first wins."""
    parent = folder.parent
    parent.mkdir(parents=True, exist_ok=True)
    for old in parent.glob(folder.name + ".tmp*"):  # a killed conversion's, not a live one's
        if old.is_dir() and time.time() - old.stat().st_mtime > STALE_TMP_S:
            shutil.rmtree(old, ignore_errors=True)
    tmp = Path(tempfile.mkdtemp(prefix=folder.name + ".tmp", dir=parent))
    try:
        convert_visual_meshes(tmp, robot)
        if replace:
            trash = Path(tempfile.mkdtemp(prefix=folder.name + ".tmp-damaged", dir=parent))
            with contextlib.suppress(FileNotFoundError):  # another process moved it first
                os.rename(folder, trash / folder.name)
            shutil.rmtree(trash, ignore_errors=True)
        try:
            os.rename(tmp, folder)  # atomic; fails if another process got there first
        except OSError:
            if not (folder / _MANIFEST).is_file():
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return tuple(read_cache(folder))


def _warn(message: str) -> None:
    warnings.warn(f"vs_mujoco: {message}", RuntimeWarning, stacklevel=3)


@lru_cache(maxsize=8)
def visual_parts(robot: RobotDescription = DEFAULT_ROBOT) -> tuple[VisualPart, ...] | None:
    """The converted visual meshes (converted and cached on first use, checked against
    their checksums on every first use in a process), or None with a one-line warning if
    that is impossible here (the external view then draws the collision meshes). A damaged
    cache (a file changed, missing or unreadable, a garbled manifest) is converted again,
    with one warning."""
    damaged, folder = None, None
    try:
        folder = cache_folder(robot)
        if folder.exists():
            try:
                return tuple(read_cache(folder))
            except (OSError, ValueError) as e:
                damaged = _one_line(e)
        parts = _install(folder, replace=damaged is not None, robot=robot)
    except Exception as e:  # any failure: fall back, say why in one line
        cache = f"the cache {folder} is damaged ({damaged}) and " if damaged else ""
        _warn(f"the {robot.title}'s visual meshes are unavailable ({cache}{_one_line(e)}); the "
              "external view draws the collision meshes. Install the converter with: pip "
              "install trimesh pycollada")
        return None
    if damaged:
        _warn(f"the visual-mesh cache {folder} was damaged ({damaged}); its meshes were "
              "converted again")
    return parts


def _one_line(e: BaseException) -> str:
    return f"{type(e).__name__}: {e}".splitlines()[0]
