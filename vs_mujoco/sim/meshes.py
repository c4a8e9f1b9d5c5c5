"""The Panda's visual meshes, converted once from example-robot-data's COLLADA files.

MuJoCo cannot load COLLADA (``.dae``), the format of the URDF's visual meshes, so the arm
is simulated and seen by the hand camera with its collision STLs. For the external view
(video, ``vs-mujoco render``) :func:`visual_parts` converts each link's visual mesh with
trimesh (and pycollada) into one OBJ per material colour, in the link's frame (the URDF's
visual origin applied), its duplicate vertices merged and its faces decimated to
:data:`FACE_FRACTION` of their number (fast-simplification's quadric decimation, through
trimesh; skipped if that package is missing), and caches them outside the repository, in
``$VS_MUJOCO_CACHE`` or ``$XDG_CACHE_HOME/vs_mujoco`` (default ``~/.cache/vs_mujoco``), in a
folder named after the installed example-robot-data version and :data:`FORMAT`. The cache is
written to a temporary folder and renamed into place, so concurrent runs (a sweep's workers)
never see half of it.

Where the conversion cannot run (trimesh or pycollada missing, an unreadable file, a cache
that cannot be written) :func:`visual_parts` returns None with a one-line warning, and the
external view draws the collision meshes.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import shutil
import tempfile
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vs_mujoco.exceptions import DependencyError
from vs_mujoco.sim.robot import urdf_text

if TYPE_CHECKING:
    import trimesh

__all__ = ["FACE_FRACTION", "FORMAT", "VisualPart", "cache_folder", "cache_root",
           "convert_visual_meshes",
           "urdf_visuals", "visual_parts"]

#: version of the cache's layout; bump when the conversion changes
FORMAT = 2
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


def urdf_visuals() -> list[tuple[str, Path, np.ndarray]]:
    """Every ``<visual>`` mesh of the Panda URDF: (link, mesh file, T_link_visual (4, 4))."""
    from scipy.spatial.transform import Rotation

    out = []
    for link in ET.fromstring(urdf_text()).iter("link"):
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


def cache_folder() -> Path:
    """The folder of the converted meshes in :func:`cache_root`, named after the installed
    example-robot-data version and :data:`FORMAT`."""
    erd = importlib.metadata.version("example-robot-data")
    return cache_root() / f"panda_visual-erd{erd}-f{FORMAT}"


def convert_visual_meshes(dest: Path) -> list[VisualPart]:
    """Convert the URDF's visual meshes into ``dest`` (OBJ files and a manifest), now.

    Raises:
        ImportError: trimesh or pycollada is not installed.
        DependencyError: a visual mesh file of example-robot-data holds no mesh.
        OSError, ValueError: trimesh cannot read or write a mesh.
    """
    import trimesh

    parts = []
    manifest = []
    for k, (link, src, T) in enumerate(urdf_visuals()):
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
            manifest.append({"link": link, "file": name, "rgba": rgba, "source": src.name})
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


def _read_manifest(folder: Path) -> list[VisualPart]:
    """The parts listed in a cache folder's manifest.

    Raises:
        DependencyError: the manifest's ``format`` is not :data:`FORMAT`.
        OSError: a listed mesh file is missing.
    """
    data = json.loads((folder / _MANIFEST).read_text())
    if data.get("format") != FORMAT:
        raise DependencyError(
            f"{folder / _MANIFEST}: [format] is {data.get('format')!r}, this version of "
            f"vs_mujoco reads {FORMAT}; delete the folder {folder} and the meshes are "
            "converted again on the next run")
    parts = [VisualPart(p["link"], folder / p["file"], tuple(p["rgba"])) for p in data["parts"]]
    missing = [str(p.file) for p in parts if not p.file.is_file()]
    if missing:
        raise OSError(f"converted meshes missing: {', '.join(missing[:3])}")
    return parts


@lru_cache(maxsize=1)
def visual_parts() -> tuple[VisualPart, ...] | None:
    """The converted visual meshes (converted and cached on first use), or None with a
    one-line warning if that is impossible here (the external view then draws the collision
    meshes)."""
    try:
        folder = cache_folder()
        if (folder / _MANIFEST).is_file():
            return tuple(_read_manifest(folder))
        folder.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=folder.name + ".tmp", dir=folder.parent))
        try:
            convert_visual_meshes(tmp)
            try:
                os.rename(tmp, folder)  # atomic; fails if another process got there first
            except OSError:
                if not (folder / _MANIFEST).is_file():
                    raise
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)
        return tuple(_read_manifest(folder))
    except Exception as e:  # any failure: fall back, say why in one line
        reason = f"{type(e).__name__}: {e}".splitlines()[0]
        warnings.warn(f"vs_mujoco: the Panda's visual meshes are unavailable ({reason}); the "
                      "external view draws the collision meshes. Install them with: pip "
                      "install trimesh pycollada", RuntimeWarning, stacklevel=2)
        return None
