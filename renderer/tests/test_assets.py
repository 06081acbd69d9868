"""glTF loading and the GL pass: metric depth, placement, textures, animation, bad files."""

import json
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from instantxr.renderer.assets.gltf import AssetError, Model, Node, Primitive, load
from instantxr.renderer.assets.raster import Draw, Rasteriser
from instantxr.renderer.assets.write import checker, cube, example_asset, write_glb
from instantxr.renderer.camera import Intrinsics, Tile, look_at

OUT = Path(__file__).resolve().parents[2] / "test-out" / "assets"  # saved images, git-ignored
SAMPLES = ["Box", "BoxTextured", "BoxAnimated", "Avocado", "Duck"]
TEXTURED = {"BoxTextured", "Avocado", "Duck"}


@pytest.fixture(scope="module")
def raster():
    r = Rasteriser()
    yield r
    r.release()


def plane(depth_at_centre: float, slope: float = 0.0) -> Model:
    """A large quad in camera space: -z = depth + slope * x."""
    xs = np.array([-60.0, 60.0])
    quad = [(x, y, -(depth_at_centre + slope * x)) for x, y in ((xs[0], -60), (xs[1], -60), (xs[1], 60), (xs[0], 60))]
    return Model("plane", [Primitive(0, np.array(quad, np.float32), np.array([0, 1, 2, 0, 2, 3], np.uint32))],
                 [Node(-1, None)], [0], [])


@pytest.mark.parametrize("d", [0.3, 2.5, 40.0])
def test_plane_depth_is_metric_along_the_axis(raster, d):
    k = Intrinsics(100.0, 110.0, 70.3, 44.1, 160, 100)  # off-centre principal point, non-square pixels
    c2w = look_at((1.0, 2.0, 3.0), (0.3, 1.5, -1.0))
    layer = raster.draw([Draw(plane(d), c2w)], k, c2w)
    for v, u in [(50, 80), (0, 0), (0, 159), (99, 0), (99, 159)]:
        assert abs(layer.depth[v, u] / d - 1) < 1e-3, (u, v, layer.depth[v, u])
    # A tilted plane: depth at each pixel from the pinhole model, z = d / (1 - slope * x_n).
    layer = raster.draw([Draw(plane(d, slope=0.2), c2w)], k, c2w)
    xn = (np.arange(k.w) + 0.5 - k.cx) / k.fl_x
    expected = np.broadcast_to(d / (1 - 0.2 * xn), (k.h, k.w))
    assert np.max(np.abs(layer.depth / expected - 1)) < 1e-3
    # A tile is the same pixels as the full frame.
    tile = raster.draw([Draw(plane(d, slope=0.2), c2w)], k, c2w, Tile(100, 60, 60, 40))
    np.testing.assert_allclose(tile.depth, layer.depth[60:100, 100:160], rtol=1e-4)


def test_nothing_in_view_costs_no_gl_pass(raster):
    k = Intrinsics(100.0, 100.0, 80, 50, 160, 100)
    c2w = np.eye(4)
    behind = Draw(plane(2.0), np.diag([1.0, 1.0, -1.0, 1.0]))  # mirrored behind the camera
    aside = Draw(Model("box", [Primitive(0, cube(0.1)[0].astype(np.float32), cube()[3].astype(np.uint32))],
                       [Node(-1, None)], [0], []), np.array([[1, 0, 0, 5.0], [0, 1, 0, 0], [0, 0, 1, -1.0],
                                                              [0, 0, 0, 1]]))
    before = raster.draw_calls
    assert raster.draw([behind, aside], k, c2w) is None
    assert raster.draw_calls == before


def place_in_view(model: Model, extent_m: float = 0.6, time: float = 0.0):
    """A placement scaling the model to extent_m, centred 2 m in front of a camera at the origin."""
    b = model.bounds(time)
    s = extent_m / float((b[1] - b[0]).max())
    m = np.diag([s, s, s, 1.0])
    m[:3, 3] = np.array([0.0, 0.0, -2.0]) - s * (b[0] + b[1]) / 2
    return m


def projected_box(model: Model, m: np.ndarray, k: Intrinsics, time: float = 0.0):
    b = model.bounds(time)
    c = np.array([[b[(i >> a) & 1][a] for a in range(3)] for i in range(8)]) @ m[:3, :3].T + m[:3, 3]
    u = k.fl_x * c[:, 0] / -c[:, 2] + k.cx
    v = -k.fl_y * c[:, 1] / -c[:, 2] + k.cy
    return u.min(), u.max(), v.min(), v.max()


def mask_box(alpha):
    ys, xs = np.nonzero(alpha)
    return xs.min(), xs.max() + 1, ys.min(), ys.max() + 1


def save(name: str, rgb: np.ndarray) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    Image.fromarray((np.clip(rgb, 0, 1) * 255).astype(np.uint8)).save(OUT / f"{name}.png")


@pytest.mark.parametrize("name", SAMPLES)
def test_sample_models_load_and_render_in_place(dataset, raster, name):
    model = load(dataset("gltf") / f"{name}.glb")
    k = Intrinsics(300.0, 300.0, 160, 120, 320, 240)
    m = place_in_view(model)
    layer = raster.draw([Draw(model, m)], k, np.eye(4))
    save(name, layer.rgb)
    u0, u1, v0, v1 = projected_box(model, m, k)
    x0, x1, y0, y1 = mask_box(layer.alpha)
    # The silhouette lies inside the projected bounding box and spans most of it.
    assert x0 >= u0 - 1 and x1 <= u1 + 1 and y0 >= v0 - 1 and y1 <= v1 + 1
    assert (x1 - x0) > 0.6 * (u1 - u0) and (y1 - y0) > 0.6 * (v1 - v0)
    # The nearest covered depth is the model's, in front of its centre at 2 m.
    assert 2.0 - 0.6 < layer.depth[layer.alpha > 0].min() < 2.0
    if name in TEXTURED:
        # With the texture replaced by its mean colour, the picture changes: the texture is sampled.
        flat = load(dataset("gltf") / f"{name}.glb")
        for p in flat.primitives:
            p.texture = np.broadcast_to(p.texture.reshape(-1, 4).mean(0).astype(np.uint8), (1, 1, 4)).copy()
        plain = raster.draw([Draw(flat, m)], k, np.eye(4))
        on = layer.alpha > 0
        detail = np.abs(layer.rgb[on] - plain.rgb[on]).mean()
        assert detail > 0.02, f"{name}: texture not visible (mean difference {detail:.3f})"


def test_box_matches_its_projection_exactly(dataset, raster):
    model = load(dataset("gltf") / "Box.glb")
    k = Intrinsics(300.0, 300.0, 160, 120, 320, 240)
    m = place_in_view(model)
    x0, x1, y0, y1 = mask_box(raster.draw([Draw(model, m)], k, np.eye(4)).alpha)
    u0, u1, v0, v1 = projected_box(model, m, k)
    assert max(abs(x0 - u0), abs(x1 - u1), abs(y0 - v0), abs(y1 - v1)) <= 1.0


def test_animation_is_sampled_at_scene_time_and_loops(dataset, raster):
    model = load(dataset("gltf") / "BoxAnimated.glb")
    assert model.duration > 0
    k = Intrinsics(300.0, 300.0, 160, 120, 320, 240)
    m = place_in_view(model, 1.0, time=1.5)
    frames = [raster.draw([Draw(model, m, t)], k, np.eye(4)) for t in (0.0, 1.5, 1.5 + model.duration)]
    save("BoxAnimated_t1.5", frames[1].rgb)
    assert (frames[0].alpha != frames[1].alpha).mean() > 0.005  # the inner box flew out of the outer one
    np.testing.assert_array_equal(frames[1].alpha, frames[2].alpha)  # and loops


def test_builtin_asset_texture_orientation(tmp_path, raster):
    """The checker's red corner (texture row 0, column 0 = uv (0, 0)) lands where uv says."""
    model = load(example_asset(tmp_path / "cube.glb"))
    assert model.duration == pytest.approx(4.0)
    k = Intrinsics(300.0, 300.0, 160, 120, 320, 240)
    m = place_in_view(model, 1.0)
    layer = raster.draw([Draw(model, m)], k, np.eye(4))  # the +z face, seen head on
    # On the +z face uv (0, 0) is the (-x, +y) corner: the image's top left.
    x0, x1, y0, y1 = mask_box(layer.alpha)
    top_left = layer.rgb[y0 + 3, x0 + 3]
    bottom_right = layer.rgb[y1 - 4, x1 - 4]
    assert top_left[0] > 2 * top_left[2], top_left  # red
    assert not (bottom_right[0] > 2 * bottom_right[2] and bottom_right[1] < 0.3), bottom_right


# -- bad files: a clear error naming the asset ------------------------------------------------------


def good_glb(path: Path, **kw) -> Path:
    p, n, uv, idx = cube()
    return write_glb(path, p, idx, n, uv, kw.pop("texture", checker(16, 4)), **kw)


def test_truncated_and_corrupt_files(tmp_path):
    data = good_glb(tmp_path / "ok.glb").read_bytes()
    load(tmp_path / "ok.glb")
    (tmp_path / "cut.glb").write_bytes(data[: len(data) // 2])
    with pytest.raises(AssetError, match=r"^cut.glb: truncated"):
        load(tmp_path / "cut.glb")
    bad = bytearray(data)
    bad[30:60] = b"\xff" * 30  # inside the JSON chunk
    (tmp_path / "corrupt.glb").write_bytes(bytes(bad))
    with pytest.raises(AssetError, match=r"^corrupt.glb: "):
        load(tmp_path / "corrupt.glb")
    (tmp_path / "noise.glb").write_bytes(np.random.default_rng(0).bytes(5000))
    with pytest.raises(AssetError, match=r"^noise.glb: "):
        load(tmp_path / "noise.glb")
    with pytest.raises(AssetError, match="missing.glb"):
        load(tmp_path / "missing.glb")


def test_accessor_past_the_buffer(tmp_path):
    p, n, uv, idx = cube()
    path = write_glb(tmp_path / "a.glb", p, idx, n, uv)
    data = path.read_bytes()
    js_len = struct.unpack_from("<I", data, 12)[0]
    gltf = json.loads(data[20 : 20 + js_len])
    gltf["accessors"][0]["count"] = 10_000
    write_glb(tmp_path / "b.glb", p, idx, n, uv, extra={"accessors": gltf["accessors"]})
    with pytest.raises(AssetError, match=r"^b.glb: accessors\[0\] reads past the end"):
        load(tmp_path / "b.glb")


def test_unsupported_required_extension(tmp_path):
    good_glb(tmp_path / "draco.glb", extra={"extensionsRequired": ["KHR_draco_mesh_compression"],
                                            "extensionsUsed": ["KHR_draco_mesh_compression"]})
    with pytest.raises(AssetError, match="draco.glb: requires unsupported extension.*KHR_draco_mesh_compression"):
        load(tmp_path / "draco.glb")


def png_header_only(w: int, h: int) -> np.ndarray:
    """The bytes of a PNG whose header claims w x h and that has no pixel data."""
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    idat = zlib.compress(b"\0" * 64)  # a token of pixel data: the decoder must never get this far
    chunk += struct.pack(">I", len(idat)) + b"IDAT" + idat + struct.pack(">I", zlib.crc32(b"IDAT" + idat))
    return b"\x89PNG\r\n\x1a\n" + chunk


@pytest.mark.parametrize("side", [9000, 200_000])
def test_absurd_texture_size(tmp_path, side):
    path = good_glb(tmp_path / "huge.glb")
    data = path.read_bytes()
    js_len = struct.unpack_from("<I", data, 12)[0]
    gltf = json.loads(data[20 : 20 + js_len])
    binary = data[20 + js_len + 8 :]
    png = png_header_only(side, side)
    view = gltf["bufferViews"][gltf["images"][0]["bufferView"]]
    binary = binary[: view["byteOffset"]] + png + binary[view["byteOffset"] + view["byteLength"] :]
    view["byteLength"] = len(png)
    gltf["buffers"][0]["byteLength"] = len(binary)
    js = json.dumps(gltf).encode()
    js += b" " * (-len(js) % 4)
    binary += b"\0" * (-len(binary) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js + struct.pack("<II", len(binary), 0x004E4942) + binary
    path.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body)
    with pytest.raises(AssetError, match=r"^huge.glb: images\[0\] is (9000x9000, larger|absurdly large)"):
        load(path)


def test_model_without_geometry(tmp_path):
    good_glb(tmp_path / "empty.glb", extra={"nodes": [{"name": "nothing"}]})
    with pytest.raises(AssetError, match="^empty.glb: no triangle geometry"):
        load(tmp_path / "empty.glb")


def test_gltf_with_external_buffer(tmp_path, raster):
    """.gltf + .bin beside it; a buffer URI outside the folder is refused."""
    p, n, uv, idx = cube()
    glb = write_glb(tmp_path / "c.glb", p, idx, n).read_bytes()
    js_len = struct.unpack_from("<I", glb, 12)[0]
    gltf = json.loads(glb[20 : 20 + js_len])
    (tmp_path / "c.bin").write_bytes(glb[20 + js_len + 8 :])
    gltf["buffers"][0]["uri"] = "c.bin"
    (tmp_path / "c.gltf").write_text(json.dumps(gltf))
    model = load(tmp_path / "c.gltf")
    assert model.bounds().tolist() == [[-0.5] * 3, [0.5] * 3]
    gltf["buffers"][0]["uri"] = "../../etc/passwd"
    (tmp_path / "evil.gltf").write_text(json.dumps(gltf))
    with pytest.raises(AssetError, match="evil.gltf: file '../../etc/passwd' not found beside the model"):
        load(tmp_path / "evil.gltf")


def glb_json(path: Path) -> tuple[dict, bytes]:
    data = path.read_bytes()
    js_len = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20 : 20 + js_len]), data[20 + js_len + 8 :]


@pytest.mark.parametrize("stride", [-12, 2, 6, 256, 1.5])
def test_a_bad_byte_stride_is_refused_before_reading(tmp_path, stride):
    """Before: a negative stride passed the bounds check and as_strided read outside the buffer (a 404-byte
    .glb segfaulted `asset add`; with COLOR_0, heap bytes became the model's colours)."""
    p, n, uv, idx = cube()
    gltf, _ = glb_json(write_glb(tmp_path / "a.glb", p, idx, n, uv))
    views = gltf["bufferViews"]
    views[gltf["accessors"][0]["bufferView"]]["byteStride"] = stride
    write_glb(tmp_path / "s.glb", p, idx, n, uv, extra={"bufferViews": views})
    with pytest.raises(AssetError, match=r"^s.glb: accessors\[0\]: byteStride"):
        load(tmp_path / "s.glb")


@pytest.mark.parametrize("count", [50_000_000, 10**12])
@pytest.mark.parametrize("attribute", ["POSITION", "COLOR_0"])
def test_a_huge_count_without_data_is_refused_before_allocating(tmp_path, count, attribute, monkeypatch):
    """Before: an accessor without a bufferView became np.zeros(count): 276 bytes -> 798 MB, and 1e12 a
    MemoryError traceback. Now a vertex attribute must match POSITION's count before it is decoded, and a
    model's arrays and pixels together have a budget."""
    p, n, uv, idx = cube()
    gltf, _ = glb_json(write_glb(tmp_path / "a.glb", p, idx, n, uv))
    acc = gltf["accessors"]
    acc.append({"componentType": 5126, "count": count, "type": "VEC4" if attribute == "COLOR_0" else "VEC3"})
    meshes = gltf["meshes"]
    meshes[0]["primitives"][0]["attributes"][attribute] = len(acc) - 1
    write_glb(tmp_path / "z.glb", p, idx, n, uv, extra={"accessors": acc, "meshes": meshes})
    zeros = np.zeros
    monkeypatch.setattr(np, "zeros", lambda shape, *a, **k: zeros(shape, *a, **k) if np.prod(shape) < 1e6 else
                        pytest.fail(f"allocated {shape}"))
    expected = "COLOR_0 and POSITION counts differ" if attribute == "COLOR_0" else \
        r"accessors\[\d+\] would decode to \d+ bytes, past the model's limit for arrays"
    with pytest.raises(AssetError, match=rf"^z.glb: .*{expected}"):
        load(tmp_path / "z.glb")


def test_a_texture_shared_by_many_primitives_is_decoded_once(tmp_path, monkeypatch):
    """Before: a 20 KB model of 40 primitives sharing one texture decoded it 40 times (724 MB)."""
    p, n, uv, idx = cube()
    gltf, _ = glb_json(write_glb(tmp_path / "a.glb", p, idx, n, uv, checker(64, 8)))
    meshes = gltf["meshes"]
    meshes[0]["primitives"] *= 40
    write_glb(tmp_path / "many.glb", p, idx, n, uv, checker(64, 8), extra={"meshes": meshes})
    import PIL.Image

    opened = []
    real = PIL.Image.open
    monkeypatch.setattr(PIL.Image, "open", lambda *a, **k: opened.append(1) or real(*a, **k))
    model = load(tmp_path / "many.glb")
    assert len(model.primitives) == 40 and len(opened) == 1
    assert all(pr.texture is model.primitives[0].texture for pr in model.primitives)


def test_asset_add_of_a_gltf_brings_its_buffers_and_textures(tmp_path):
    """Before: `asset add` copied the .gltf alone and said "placed"; every render then left it out (its .bin
    was not found beside the copy). glTF's multi-file form is its most common one."""
    import subprocess
    import sys

    from instantxr.renderer.assets.placement import read_placements
    from instantxr.renderer.example import write_example

    p, n, uv, idx = cube()
    gltf, binary = glb_json(write_glb(tmp_path / "c.glb", p, idx, n, uv, checker(16, 4)))
    src = tmp_path / "model"
    (src / "textures").mkdir(parents=True)
    (src / "my mesh.bin").write_bytes(binary)
    img = gltf["images"][0]
    view = gltf["bufferViews"][img.pop("bufferView")]
    (src / "textures" / "checker.png").write_bytes(binary[view["byteOffset"] : view["byteOffset"] + view["byteLength"]])
    img["uri"], img["mimeType"] = "textures/checker.png", "image/png"
    gltf["buffers"][0]["uri"] = "my%20mesh.bin"
    (src / "Helmet.gltf").write_text(json.dumps(gltf))
    (src / "unrelated.txt").write_text("not part of the model")
    scene = tmp_path / "scene"
    write_example(tmp_path / "photos", 4, 32, 24)
    subprocess.run([sys.executable, "-m", "instantxr.renderer.cli", "reconstruct", str(tmp_path / "photos"),
                    str(scene)], check=True, capture_output=True)
    r = subprocess.run([sys.executable, "-m", "instantxr.renderer.cli", "asset", "add", str(scene),
                        str(src / "Helmet.gltf")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    (placed,) = read_placements(scene)
    copied = sorted(str(f.relative_to(scene)) for f in (scene / "assets").rglob("*") if f.is_file())
    assert copied == ["assets/Helmet/Helmet.gltf", "assets/Helmet/my mesh.bin", "assets/Helmet/textures/checker.png"]
    src.rename(tmp_path / "model-moved")  # the scene no longer depends on where the model came from
    model = load(placed.path(scene))
    assert model.primitives[0].texture is not None and model.bounds().tolist() == [[-0.5] * 3, [0.5] * 3]
