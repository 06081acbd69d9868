"""Make a scene's assets exactly a given list (`instantxr asset sync`, the operator's assets stage).

Each entry is {"name", "source", "transform": {"translation", "rotation", "scale"}} as in a Scene's spec: the
source is an http(s) URL of a .glb, or photos/PATH inside the photo set. Every model is fetched into
SCENE/assets/, loaded once to prove it can be drawn, and only then is SCENE/assets.json replaced, so a bad
asset leaves the previous layout in place and the error names it.
"""

from __future__ import annotations

import shutil
from pathlib import Path, PurePosixPath

from ..artifact import ArtifactError
from ..fetch import download, is_url
from .gltf import AssetError, beside, external_files, load
from .placement import Placement, write_placements

MAX_MODEL_BYTES = 512 << 20


def _source(entry: dict, dst_dir: Path, photos: Path | None, allow_private: bool) -> Path:
    name, src = entry["name"], str(entry.get("source", ""))
    suffix = PurePosixPath(src.split("?", 1)[0]).suffix.lower()
    if suffix not in (".glb", ".gltf"):
        raise ArtifactError(f"asset {name!r}: {src!r} is not a .glb or .gltf")
    if is_url(src):
        if suffix != ".glb":
            raise ArtifactError(f"asset {name!r}: a downloaded model must be one .glb (a .gltf names other files)")
        dst = dst_dir / f"{name}.glb"
        download(src, dst, MAX_MODEL_BYTES, allow_private=allow_private)
        return dst
    rel = PurePosixPath(src)
    if rel.parts[:1] != ("photos",) or ".." in rel.parts or photos is None:
        raise ArtifactError(f"asset {name!r}: the source must be an http(s) URL or photos/PATH in the photo set")
    path = Path(photos, *rel.parts[1:])
    if not path.is_file():
        raise ArtifactError(f"asset {name!r}: {src} is not in the photo set")
    return copy_model(path, dst_dir, name)


def copy_model(src: Path, dst_dir: Path, name: str) -> Path:
    """Copy a model into a scene's assets folder with the files it names (a .gltf's .bin and textures, at
    the same relative paths, in a folder of its own); returns the copy's path. The model must have loaded."""
    try:
        files = external_files(src)
    except AssetError as e:
        raise ArtifactError(f"asset {name!r}: {e}") from e
    if not files:
        dst = dst_dir / f"{name}{src.suffix.lower()}"
        if dst.resolve() != src.resolve():
            shutil.copyfile(src, dst)
        return dst
    folder = dst_dir / name
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    root = src.parent.resolve()
    for uri in files:
        path = beside(src.parent, uri)
        if path is None:
            raise ArtifactError(f"asset {name!r}: {uri!r} is not beside {src.name}")
        out = folder / path.relative_to(root)
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, out)
    shutil.copyfile(src, folder / src.name)
    return folder / src.name


def sync(scene: Path, spec: list, photos: Path | None = None, allow_private: bool = False) -> list[Placement]:
    if not isinstance(spec, list) or not all(isinstance(e, dict) and isinstance(e.get("name"), str) for e in spec):
        raise ArtifactError("the asset list must be a JSON list of objects with a name")
    names = [e["name"] for e in spec]
    if len(set(names)) != len(names):
        raise ArtifactError("asset names must be unique")
    dst_dir = Path(scene) / "assets"
    dst_dir.mkdir(exist_ok=True)
    placed = []
    for e in spec:
        path = _source(e, dst_dir, photos, allow_private)
        try:
            load(path, e["name"])
        except AssetError as err:
            raise ArtifactError(f"asset {e['name']!r}: {err}") from err
        t = e.get("transform") or {}
        placed.append(Placement(e["name"], str(path.relative_to(scene)), t.get("translation", (0.0, 0.0, 0.0)),
                                t.get("rotation", (0.0, 0.0, 0.0, 1.0)), t.get("scale", 1.0)))
    write_placements(scene, placed)
    return placed
