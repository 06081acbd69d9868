"""glTF 2.0 loading (.glb and .gltf) into flat numpy geometry plus a node hierarchy.

Read with the standard library and numpy: the container is a JSON document and
binary buffers, and decoding an accessor is a strided view of a buffer. Owning the
parser means every failure names the asset and the field that is wrong.

Supported: the default scene's node hierarchy (matrix or TRS), triangle primitives
(lists, strips, fans), POSITION / NORMAL / TEXCOORD_n / COLOR_0, indices, the
base-colour factor and texture, KHR_materials_unlit, and animations of translation,
rotation and scale (STEP, LINEAR, CUBICSPLINE), sampled at any time (looping).
Ignored gracefully: normal, occlusion, emissive and metallic-roughness maps, cameras,
lights, skins (drawn in the bind pose), morph targets, points and lines.
"""

from __future__ import annotations

import base64
import io
import json
import struct
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote

import numpy as np
from PIL import Image

MAX_FILE_BYTES = 1 << 30
MAX_TEXTURE_SIDE = 8192  # larger textures are refused: no GPU takes more, and they exhaust memory
MAX_PIXEL_BYTES = 1 << 30  # what one model's textures may decode to, checked before decoding
ARRAY_BYTES_PER_FILE_BYTE = 8  # accessors decode to float32: at most 4x their bytes (uint8), plus slack
SUPPORTED_REQUIRED = {"KHR_materials_unlit"}  # a model *requiring* anything else cannot be drawn correctly

_DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_GLB_MAGIC, _CHUNK_JSON, _CHUNK_BIN = b"glTF", 0x4E4F534A, 0x004E4942


class AssetError(ValueError):
    """A model that cannot be used; the message starts with the asset's name."""


@dataclass
class Primitive:
    node: int  # the node whose world transform places it
    positions: np.ndarray  # [n, 3] float32
    indices: np.ndarray  # [m] uint32, triangles
    normals: np.ndarray | None = None  # [n, 3]
    uv: np.ndarray | None = None  # [n, 2]
    colours: np.ndarray | None = None  # [n, 4] in [0, 1]
    base_colour: tuple = (1.0, 1.0, 1.0, 1.0)
    texture: np.ndarray | None = None  # [h, w, 4] uint8, rows top first
    unlit: bool = False


@dataclass
class Channel:
    node: int
    path: str  # "translation" | "rotation" | "scale"
    times: np.ndarray  # [k]
    values: np.ndarray  # [k, 3 or 4], or [k, 3, 3 or 4] for CUBICSPLINE (in-tangent, value, out-tangent)
    interpolation: str


@dataclass
class Node:
    parent: int  # -1 for a root
    matrix: np.ndarray | None  # local 4x4 when given as a matrix (not animatable)
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    r: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))  # quaternion x, y, z, w
    s: np.ndarray = field(default_factory=lambda: np.ones(3))


@dataclass
class Model:
    name: str
    primitives: list[Primitive]
    nodes: list[Node]
    order: list[int]  # nodes of the default scene, parents before children
    channels: list[Channel]

    @property
    def duration(self) -> float:
        return max((float(c.times[-1]) for c in self.channels), default=0.0)

    def node_matrices(self, time: float = 0.0) -> dict[int, np.ndarray]:
        """Model-from-node 4x4 of every node of the default scene at a scene time (animations loop)."""
        if self.duration > 0:
            time = time % self.duration
        trs = {i: [n.t, n.r, n.s] for i, n in enumerate(self.nodes) if n.matrix is None}
        for c in self.channels:
            if c.node in trs:
                trs[c.node][("translation", "rotation", "scale").index(c.path)] = _sample(c, time)
        world: dict[int, np.ndarray] = {}
        for i in self.order:
            n = self.nodes[i]
            local = n.matrix if n.matrix is not None else compose_trs(*trs[i])
            world[i] = local if n.parent < 0 else world[n.parent] @ local
        return world

    def bounds(self, time: float = 0.0) -> np.ndarray:
        """[2, 3] box around the model at a time, in model space."""
        mats = self.node_matrices(time)
        pts = []
        for p in self.primitives:
            corners = box_corners(np.stack([p.positions.min(0), p.positions.max(0)]))
            pts.append(corners @ mats[p.node][:3, :3].T + mats[p.node][:3, 3])
        pts = np.vstack(pts)
        return np.stack([pts.min(0), pts.max(0)])


def box_corners(box: np.ndarray) -> np.ndarray:
    """The 8 corners of a box [2, 3] (min, max).  [8, 3]"""
    return np.array([[box[(c >> a) & 1][a] for a in range(3)] for c in range(8)])


def quat_matrix(q) -> np.ndarray:
    x, y, z, w = np.asarray(q, dtype=np.float64) / max(np.linalg.norm(q), 1e-12)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def compose_trs(t, r, s) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = quat_matrix(r) * np.asarray(s, dtype=np.float64)[None, :]
    m[:3, 3] = t
    return m


def _slerp(a: np.ndarray, b: np.ndarray, u: float) -> np.ndarray:
    if np.dot(a, b) < 0:
        b = -b
    dot = min(float(np.dot(a, b)), 1.0)
    if dot > 0.9995:  # nearly equal: lerp is exact enough and avoids dividing by sin(0)
        q = a + u * (b - a)
    else:
        th = np.arccos(dot)
        q = (np.sin((1 - u) * th) * a + np.sin(u * th) * b) / np.sin(th)
    return q / np.linalg.norm(q)


def _sample(c: Channel, time: float) -> np.ndarray:
    ts = c.times
    cubic = c.interpolation == "CUBICSPLINE"
    vals = c.values[:, 1] if cubic else c.values
    if time <= ts[0]:
        return vals[0]
    if time >= ts[-1]:
        return vals[-1]
    i = int(np.searchsorted(ts, time, side="right")) - 1
    dt = float(ts[i + 1] - ts[i])
    u = (time - ts[i]) / dt
    if c.interpolation == "STEP":
        return vals[i]
    if cubic:
        p0, m0, p1, m1 = c.values[i, 1], c.values[i, 2] * dt, c.values[i + 1, 1], c.values[i + 1, 0] * dt
        u2, u3 = u * u, u * u * u
        v = (2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * m0 + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * m1
        return v / np.linalg.norm(v) if c.path == "rotation" else v
    if c.path == "rotation":
        return _slerp(vals[i], vals[i + 1], u)
    return vals[i] + u * (vals[i + 1] - vals[i])


# -- parsing -------------------------------------------------------------------------------------------


class _Doc:
    """One parsed glTF document: the JSON plus its loaded buffers."""

    def __init__(self, name: str, gltf: dict, folder: Path | None = None):
        self.name, self.j, self.folder = name, gltf, folder
        self.buffers: list[bytes] = []
        # What this document may still decode to, checked before allocating: its arrays in proportion to
        # the data it carries (a 276-byte file cannot ask for 800 MB), its textures up to a fixed total.
        self.budget = {"arrays": 16 << 20, "pixels": MAX_PIXEL_BYTES}
        self._images: dict[int, np.ndarray] = {}  # decoded once, however many primitives use a texture

    def add_buffer(self, data: bytes) -> None:
        self.buffers.append(data)
        self.budget["arrays"] += ARRAY_BYTES_PER_FILE_BYTE * len(data)

    def spend(self, nbytes: int, what: str, kind: str = "arrays") -> None:
        if nbytes > self.budget[kind]:
            self.fail(f"{what} would decode to {nbytes} bytes, past the model's limit for {kind} "
                      f"({self.budget[kind]} bytes left)")
        self.budget[kind] -= nbytes

    def fail(self, msg: str):
        raise AssetError(f"{self.name}: {msg}")

    def item(self, kind: str, i) -> dict:
        items = self.j.get(kind, [])
        if not isinstance(i, int) or not 0 <= i < len(items) or not isinstance(items[i], dict):
            self.fail(f"{kind}[{i}] does not exist")
        return items[i]

    def view_bytes(self, v: int) -> tuple[bytes, int, int | None]:
        bv = self.item("bufferViews", v)
        buf = self.buffers[bv.get("buffer", 0)] if 0 <= bv.get("buffer", 0) < len(self.buffers) else None
        if buf is None:
            self.fail(f"bufferViews[{v}] names a missing buffer")
        start, length = bv.get("byteOffset", 0), bv["byteLength"]
        if not isinstance(start, int) or not isinstance(length, int) or start < 0 or length < 0 or \
                start + length > len(buf):
            self.fail(f"bufferViews[{v}] runs past the end of its buffer (file truncated?)")
        return buf[start : start + length], start, bv.get("byteStride")

    def accessor(self, a: int) -> np.ndarray:
        acc = self.item("accessors", a)
        if "sparse" in acc:
            self.fail(f"accessors[{a}] is sparse, which is not supported")
        dtype, width = _DTYPES.get(acc.get("componentType")), _WIDTH.get(acc.get("type"))
        count = acc.get("count", 0)
        if dtype is None or width is None or not isinstance(count, int) or count <= 0:
            self.fail(f"accessors[{a}] has an invalid type, component type or count")
        self.spend(count * width * 4, f"accessors[{a}]")  # float32 is the widest any caller converts to
        if "bufferView" not in acc:
            return np.zeros((count, width), np.float32)
        data, _, stride = self.view_bytes(acc["bufferView"])
        item = np.dtype(dtype).itemsize * width
        if stride is not None and (not isinstance(stride, int) or not 4 <= stride <= 252 or stride % 4
                                   or stride < item):
            self.fail(f"accessors[{a}]: byteStride {stride!r} is not a multiple of 4 in {max(item, 4)}..252")
        stride = stride or item
        offset = acc.get("byteOffset", 0)
        if not isinstance(offset, int) or offset < 0 or offset + stride * (count - 1) + item > len(data):
            self.fail(f"accessors[{a}] reads past the end of its buffer view (file truncated?)")
        raw = np.lib.stride_tricks.as_strided(
            np.frombuffer(data, np.uint8, len(data) - offset, offset), (count, item), (stride, 1))
        out = np.ascontiguousarray(raw).view(dtype).reshape(count, width)
        if acc.get("normalized") and dtype != np.float32:
            out = np.maximum(out.astype(np.float32) / np.iinfo(dtype).max, -1.0)
        return out

    def image(self, i: int) -> np.ndarray:
        if i not in self._images:
            self._images[i] = self._decode_image(i)
        return self._images[i]

    def _decode_image(self, i: int) -> np.ndarray:
        img = self.item("images", i)
        if "bufferView" in img:
            data = self.view_bytes(img["bufferView"])[0]
        elif "uri" in img:
            data = _uri_bytes(self, img["uri"])
        else:
            self.fail(f"images[{i}] has neither bufferView nor uri")
        try:
            with Image.open(io.BytesIO(data)) as im:  # the header alone gives the size: check before decoding
                w, h = im.size
                if max(w, h) > MAX_TEXTURE_SIDE:
                    self.fail(f"images[{i}] is {w}x{h}, larger than {MAX_TEXTURE_SIDE} px a side")
                self.spend(w * h * 4, f"images[{i}]", "pixels")
                return np.asarray(im.convert("RGBA"))
        except Image.DecompressionBombError:
            self.fail(f"images[{i}] is absurdly large (decompression bomb)")
        except (OSError, ValueError, SyntaxError) as e:
            if isinstance(e, AssetError):
                raise
            self.fail(f"images[{i}] cannot be decoded ({e})")


def _uri_bytes(doc: _Doc, uri: str) -> bytes:
    if uri.startswith("data:"):
        try:
            return base64.b64decode(uri.split(",", 1)[1], validate=True)
        except (IndexError, ValueError):
            doc.fail("a data URI is not valid base64")
    if "://" in uri:
        doc.fail(f"external URI {uri!r} is not fetched; embed it or ship it beside the .gltf")
    path = beside(doc.folder, uri)
    if path is None:
        doc.fail(f"file {uri!r} not found beside the model")
    if path.stat().st_size > MAX_FILE_BYTES:
        doc.fail(f"file {uri!r} is larger than {MAX_FILE_BYTES} bytes")
    return path.read_bytes()


def beside(folder: Path | None, uri: str) -> Path | None:
    """The file a relative URI of a .gltf names, if it exists inside the model's folder (never outside it)."""
    if folder is None or uri.startswith("data:") or "://" in uri:
        return None
    path = (folder / unquote(uri)).resolve()
    return path if folder.resolve() in path.parents and path.is_file() else None


def external_files(path: Path) -> list[str]:
    """The files beside a .gltf that it needs (its .bin buffers, its textures), as the URIs it names them by:
    what must travel with it. A .glb carries everything, unless it too names outside files."""
    gltf, _ = _read_container(path)
    uris = [item.get("uri") for kind in ("buffers", "images") for item in gltf.get(kind, []) if isinstance(item, dict)]
    return sorted({u for u in uris if isinstance(u, str) and not u.startswith("data:") and "://" not in u})


def _read_container(path: Path) -> tuple[dict, bytes | None]:
    name = path.name
    data = path.read_bytes()
    if len(data) > MAX_FILE_BYTES:
        raise AssetError(f"{name}: {len(data)} bytes, more than {MAX_FILE_BYTES}")
    if data[:4] != _GLB_MAGIC:
        try:
            return json.loads(data.decode("utf-8")), None
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise AssetError(f"{name}: neither a .glb nor glTF JSON ({e})") from e
    if len(data) < 20:
        raise AssetError(f"{name}: truncated .glb ({len(data)} bytes)")
    _, version, length = struct.unpack_from("<4sII", data)
    if version != 2:
        raise AssetError(f"{name}: .glb container version {version}, only 2 is supported")
    if length > len(data):
        raise AssetError(f"{name}: truncated .glb (header says {length} bytes, file has {len(data)})")
    gltf, binary, pos = None, None, 12
    while pos + 8 <= length:
        size, kind = struct.unpack_from("<II", data, pos)
        chunk = data[pos + 8 : pos + 8 + size]
        if len(chunk) < size:
            raise AssetError(f"{name}: truncated .glb (a chunk runs past the end)")
        if kind == _CHUNK_JSON:
            try:
                gltf = json.loads(chunk.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as e:
                raise AssetError(f"{name}: the JSON chunk is corrupt ({e})") from e
        elif kind == _CHUNK_BIN and binary is None:
            binary = bytes(chunk)
        pos += 8 + size + (-size % 4)
    if gltf is None:
        raise AssetError(f"{name}: .glb without a JSON chunk")
    return gltf, binary


def load(path: str | Path, name: str | None = None) -> Model:
    """Load a .glb or .gltf file; AssetError (starting with the asset's name) when it cannot be used."""
    path = Path(path)
    name = name or path.name
    try:
        gltf, binary = _read_container(path)
    except OSError as e:
        raise AssetError(f"{name}: cannot read {path} ({e})") from e
    if not isinstance(gltf, dict) or not str(gltf.get("asset", {}).get("version", "")).startswith("2"):
        raise AssetError(f"{name}: not a glTF 2.0 document")
    missing = set(gltf.get("extensionsRequired", [])) - SUPPORTED_REQUIRED
    if missing:
        raise AssetError(f"{name}: requires unsupported extension(s) {', '.join(sorted(missing))}")
    doc = _Doc(name, gltf, path.parent)
    for i, b in enumerate(gltf.get("buffers", [])):
        if "uri" in b:
            doc.add_buffer(_uri_bytes(doc, b["uri"]))
        elif i == 0 and binary is not None:
            doc.add_buffer(binary)
        else:
            doc.fail(f"buffers[{i}] has no data")
    try:
        return _build(doc)
    except AssetError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as e:  # malformed fields deep in the document
        raise AssetError(f"{name}: malformed glTF ({type(e).__name__}: {e})") from e


def _build(doc: _Doc) -> Model:
    j = doc.j
    nodes_j = j.get("nodes", [])
    parent = [-1] * len(nodes_j)
    for i, n in enumerate(nodes_j):
        for c in n.get("children", []):
            doc.item("nodes", c)
            if parent[c] >= 0 or c == i:
                doc.fail(f"nodes[{c}] has two parents or is its own child")
            parent[c] = i
    if j.get("scenes"):
        roots = doc.item("scenes", j.get("scene", 0)).get("nodes", [])
    else:
        roots = [i for i, p in enumerate(parent) if p < 0]
    order, stack = [], list(reversed(roots))
    while stack:
        i = stack.pop()
        doc.item("nodes", i)
        if i in order or len(order) > len(nodes_j):
            doc.fail("the node hierarchy has a cycle")
        order.append(i)
        stack.extend(reversed(nodes_j[i].get("children", [])))
    nodes = []
    for i, n in enumerate(nodes_j):
        m = np.asarray(n["matrix"], np.float64).reshape(4, 4).T if "matrix" in n else None  # column-major
        node = Node(parent[i] if i not in roots else -1, m)
        if m is None:
            node.t = np.asarray(n.get("translation", [0, 0, 0]), np.float64)
            node.r = np.asarray(n.get("rotation", [0, 0, 0, 1]), np.float64)
            node.s = np.asarray(n.get("scale", [1, 1, 1]), np.float64)
        if any(not np.all(np.isfinite(v)) for v in (node.t, node.r, node.s) + ((m,) if m is not None else ())):
            doc.fail(f"nodes[{i}] has a non-finite transform")
        nodes.append(node)
    prims = [p for i in order if "mesh" in nodes_j[i] for p in _primitives(doc, i, nodes_j[i]["mesh"])]
    if not prims:
        doc.fail("no triangle geometry in the default scene")
    return Model(doc.name, prims, nodes, order, _channels(doc, set(order)))


def _triangles(doc: _Doc, mode: int, idx: np.ndarray) -> np.ndarray | None:
    if mode == 4:
        return idx[: len(idx) // 3 * 3]
    if mode not in (5, 6):
        return None  # points and lines: nothing to draw in a composite
    if len(idx) < 3:
        return np.zeros(0, np.uint32)
    doc.spend(len(idx) * 12, "a triangle strip or fan")
    i = np.arange(len(idx) - 2)
    if mode == 5:  # strip: every other triangle flipped to keep the winding
        odd = i % 2 == 1
        a, b = np.where(odd, idx[i + 1], idx[i]), np.where(odd, idx[i], idx[i + 1])
        tri = np.stack([a, b, idx[i + 2]], 1)
    else:  # fan
        tri = np.stack([np.full(len(i), idx[0]), idx[i + 1], idx[i + 2]], 1)
    return tri.astype(np.uint32).reshape(-1)


def _primitives(doc: _Doc, node: int, mesh: int) -> list[Primitive]:
    out = []
    for k, p in enumerate(doc.item("meshes", mesh).get("primitives", [])):
        attrs = p.get("attributes", {})
        if "POSITION" not in attrs:
            continue
        pos = doc.accessor(attrs["POSITION"]).astype(np.float32)
        if pos.shape[1] != 3 or not np.all(np.isfinite(pos)):
            doc.fail(f"meshes[{mesh}] primitive {k}: POSITION must be finite VEC3")
        idx = doc.accessor(p["indices"])[:, 0].astype(np.uint32) if "indices" in p else np.arange(
            len(pos), dtype=np.uint32)
        if idx.size and idx.max() >= len(pos):
            doc.fail(f"meshes[{mesh}] primitive {k}: an index points past the vertices")
        tri = _triangles(doc, int(p.get("mode", 4)), idx)
        if tri is None or tri.size == 0:
            continue
        prim = Primitive(node, pos, tri)
        for a in ("NORMAL", "COLOR_0", *(k for k in attrs if k.startswith("TEXCOORD_"))):
            if a in attrs and doc.item("accessors", attrs[a]).get("count") != len(pos):  # before decoding it
                doc.fail(f"meshes[{mesh}] primitive {k}: {a} and POSITION counts differ")
        if "NORMAL" in attrs:
            prim.normals = doc.accessor(attrs["NORMAL"]).astype(np.float32)
        if "COLOR_0" in attrs:
            c = doc.accessor(attrs["COLOR_0"]).astype(np.float32)
            prim.colours = np.hstack([c, np.ones((len(c), 1), np.float32)]) if c.shape[1] == 3 else c
        _material(doc, p.get("material"), prim, attrs)
        for a in ("normals", "uv", "colours"):
            v = getattr(prim, a)
            if v is not None and len(v) != len(pos):
                doc.fail(f"meshes[{mesh}] primitive {k}: {a} and POSITION counts differ")
        out.append(prim)
    return out


def _material(doc: _Doc, m, prim: Primitive, attrs: dict) -> None:
    if m is None:
        return
    mat = doc.item("materials", m)
    pbr = mat.get("pbrMetallicRoughness", {})
    prim.base_colour = tuple(float(v) for v in pbr.get("baseColorFactor", (1, 1, 1, 1)))
    prim.unlit = "KHR_materials_unlit" in mat.get("extensions", {})
    tex = pbr.get("baseColorTexture")
    if tex is not None:
        uv_attr = f"TEXCOORD_{tex.get('texCoord', 0)}"
        source = doc.item("textures", tex["index"]).get("source")
        if uv_attr in attrs and source is not None:
            prim.uv = doc.accessor(attrs[uv_attr]).astype(np.float32)
            prim.texture = doc.image(source)


def _channels(doc: _Doc, in_scene: set[int]) -> list[Channel]:
    out = []
    for a, anim in enumerate(doc.j.get("animations", [])):
        samplers = anim.get("samplers", [])
        for ch in anim.get("channels", []):
            target = ch.get("target", {})
            path, node = target.get("path"), target.get("node")
            if path not in ("translation", "rotation", "scale") or node not in in_scene:
                continue  # morph weights, or a node outside the default scene
            if doc.j["nodes"][node].get("matrix") is not None:
                doc.fail(f"animations[{a}] animates nodes[{node}], which has a matrix")
            s = samplers[ch["sampler"]]
            interp = s.get("interpolation", "LINEAR")
            times = doc.accessor(s["input"])[:, 0].astype(np.float64)
            vals = doc.accessor(s["output"]).astype(np.float64)
            width = 4 if path == "rotation" else 3
            if interp == "CUBICSPLINE":
                vals = vals.reshape(len(times), 3, width) if vals.size == len(times) * 3 * width else None
            elif vals.shape != (len(times), width):
                vals = None
            if vals is None or interp not in ("STEP", "LINEAR", "CUBICSPLINE") or np.any(np.diff(times) <= 0):
                doc.fail(f"animations[{a}]: sampler {ch['sampler']} is malformed")
            out.append(Channel(node, path, times, vals, interp))
    return out
