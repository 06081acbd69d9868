"""Writing small .glb files: the built-in example asset, and test models of our own.

The product ships its own asset so the demo and the core tests never depend on
third-party models: a cube with a checker texture and a spin animation.
"""

from __future__ import annotations

import io
import json
import struct
from pathlib import Path

import numpy as np
from PIL import Image


def _pad(b: bytes, fill: bytes = b"\0") -> bytes:
    return b + fill * (-len(b) % 4)


def write_glb(path: Path, positions, indices, normals=None, uv=None, texture: np.ndarray | None = None,
              base_colour=(1.0, 1.0, 1.0, 1.0), spin_seconds: float | None = None, extra: dict | None = None) -> Path:
    """One mesh on one node; texture [h, w, 3|4] uint8; spin_seconds: a full turn about +y, looping."""
    blobs, views, accessors = [], [], []

    def add(arr: np.ndarray, ctype: int, kind: str, target: int | None = None, minmax: bool = False) -> int:
        data = _pad(np.ascontiguousarray(arr).tobytes())
        views.append({"buffer": 0, "byteOffset": sum(len(b) for b in blobs), "byteLength": arr.nbytes,
                      **({"target": target} if target else {})})
        blobs.append(data)
        acc = {"bufferView": len(views) - 1, "componentType": ctype, "count": len(arr), "type": kind}
        if minmax:
            acc["min"], acc["max"] = arr.min(0).tolist(), arr.max(0).tolist()
        accessors.append(acc)
        return len(accessors) - 1

    pos = np.asarray(positions, np.float32)
    attrs = {"POSITION": add(pos, 5126, "VEC3", 34962, minmax=True)}
    if normals is not None:
        attrs["NORMAL"] = add(np.asarray(normals, np.float32), 5126, "VEC3", 34962)
    if uv is not None:
        attrs["TEXCOORD_0"] = add(np.asarray(uv, np.float32), 5126, "VEC2", 34962)
    idx = add(np.asarray(indices, np.uint32).reshape(-1, 1), 5125, "SCALAR", 34963)
    pbr = {"baseColorFactor": list(base_colour), "metallicFactor": 0.0}
    gltf = {"asset": {"version": "2.0", "generator": "instantxr"}, "scene": 0, "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0}], "meshes": [{"primitives": [{"attributes": attrs, "indices": idx, "material": 0}]}],
            "materials": [{"pbrMetallicRoughness": pbr}]}
    if texture is not None:
        png = io.BytesIO()
        Image.fromarray(np.asarray(texture, np.uint8)).save(png, "PNG")
        views.append({"buffer": 0, "byteOffset": sum(len(b) for b in blobs), "byteLength": len(png.getvalue())})
        blobs.append(_pad(png.getvalue()))
        gltf["images"] = [{"bufferView": len(views) - 1, "mimeType": "image/png"}]
        gltf["textures"] = [{"source": 0}]
        pbr["baseColorTexture"] = {"index": 0}
    if spin_seconds:
        times = np.linspace(0, spin_seconds, 5, dtype=np.float32).reshape(-1, 1)
        a = np.linspace(0, 2 * np.pi, 5)
        quats = np.stack([np.zeros(5), np.sin(a / 2), np.zeros(5), np.cos(a / 2)], -1).astype(np.float32)
        t_acc = add(times, 5126, "SCALAR")
        accessors[t_acc]["min"], accessors[t_acc]["max"] = [0.0], [float(spin_seconds)]
        gltf["animations"] = [{"samplers": [{"input": t_acc, "output": add(quats, 5126, "VEC4"),
                                             "interpolation": "LINEAR"}],
                               "channels": [{"sampler": 0, "target": {"node": 0, "path": "rotation"}}]}]
    binary = b"".join(blobs)
    gltf.update({"bufferViews": views, "accessors": accessors, "buffers": [{"byteLength": len(binary)}]})
    gltf.update(extra or {})
    js = _pad(json.dumps(gltf).encode(), b" ")
    body = struct.pack("<II", len(js), 0x4E4F534A) + js + struct.pack("<II", len(binary), 0x004E4942) + binary
    path = Path(path)
    path.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body)
    return path


def cube(size: float = 1.0):
    """A cube centred at the origin: positions, normals, uv (each face the whole texture), indices."""
    pos, nrm, uv, idx = [], [], [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            n = np.zeros(3)
            n[axis] = sign
            a, b = np.eye(3)[(axis + 1) % 3], np.eye(3)[(axis + 2) % 3]
            if sign < 0:
                a, b = b, a  # keep the winding counter-clockwise seen from outside
            base = len(pos)
            for s, t in ((0, 0), (1, 0), (1, 1), (0, 1)):
                pos.append((n + (2 * s - 1) * a + (2 * t - 1) * b) * size / 2)
                nrm.append(n)
                uv.append((s, 1 - t))
            idx += [base, base + 1, base + 2, base, base + 2, base + 3]
    return np.array(pos), np.array(nrm), np.array(uv), np.array(idx)


def checker(n: int = 64, squares: int = 8) -> np.ndarray:
    """A two-colour checker texture with a red corner, so orientation is visible."""
    i = (np.arange(n) * squares // n)[:, None] + (np.arange(n) * squares // n)[None, :]
    img = np.where((i % 2 == 0)[..., None], [235, 200, 40], [30, 60, 160]).astype(np.uint8)
    img[: n // squares, : n // squares] = [220, 30, 30]
    return img


def example_asset(path: Path) -> Path:
    """The built-in asset: a 1-unit checker cube that spins once every 4 s."""
    p, n, uv, idx = cube()
    return write_glb(path, p, idx, n, uv, checker(), spin_seconds=4.0)
