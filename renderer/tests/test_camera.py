import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from instantxr.renderer.camera import Intrinsics, Tile, camera_directions, gl_projection, look_at, ray_aabb, tile_rays


def test_gl_projection_matches_pixel_rays():
    """A point on a pixel's ray projects, through the GL matrix, onto that pixel's centre."""
    k = Intrinsics(200.0, 180.0, 70.3, 55.1, 160, 120)
    d = camera_directions(k)  # [h, w, 3], z = -1
    p = d * 2.5
    clip = np.concatenate([p, np.ones_like(p[..., :1])], -1) @ gl_projection(k, 0.1, 10.0).T
    ndc = clip[..., :3] / clip[..., 3:]
    u = (ndc[..., 0] + 1) / 2 * k.w
    v = (1 - (ndc[..., 1] + 1) / 2) * k.h  # GL's y is up, image rows go down
    uu, vv = np.meshgrid(np.arange(k.w) + 0.5, np.arange(k.h) + 0.5)
    np.testing.assert_allclose(u, uu, atol=1e-6)
    np.testing.assert_allclose(v, vv, atol=1e-6)


def test_tile_is_a_window_of_the_full_image():
    k = Intrinsics(100.0, 100.0, 40.0, 30.0, 80, 60)
    full = camera_directions(k)
    np.testing.assert_array_equal(camera_directions(k, Tile(10, 20, 30, 15)), full[20:35, 10:40])


@given(st.floats(-3, 3), st.floats(0.5, 2), st.floats(-3, 3))
def test_look_at_is_rigid_and_looks_at_target(x, y, z):
    eye = np.array([x, y, z])
    target = np.array([0.1, 0.7, -0.2])
    if np.linalg.norm(eye - target) < 1e-2 or np.linalg.norm(np.cross(eye - target, [0, 1, 0])) < 1e-3:
        return
    c2w = look_at(eye, target)
    r = c2w[:3, :3]
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-9)
    assert np.linalg.det(r) > 0
    fwd = -r[:, 2]
    np.testing.assert_allclose(fwd, (target - eye) / np.linalg.norm(target - eye), atol=1e-9)


def test_axis_per_unit_converts_ray_distance_to_axis_depth():
    k = Intrinsics(100.0, 100.0, 40.0, 30.0, 80, 60)
    c2w = look_at([0, 1, 2], [0, 1, 0])
    o, d, axis = tile_rays(k, c2w)
    t = 3.0
    p = o + d * t
    depth = -((p - c2w[:3, 3]) @ c2w[:3, 2])  # -z in camera space
    np.testing.assert_allclose(depth, t * axis, rtol=1e-5)


def test_numpy_and_torch_rays_are_the_same_rays():
    """The ONNX renderer (numpy) and training and the torch renderer share one ray generator and box test."""
    import torch

    k = Intrinsics(90.0, 95.0, 41.0, 29.5, 80, 60)
    c2w = look_at([0.3, 1.2, 2.0], [0, 1, 0])
    tile = Tile(10, 20, 30, 15)
    o, d, axis = tile_rays(k, c2w, tile)
    ot, dt, at = tile_rays(k, torch.tensor(c2w), tile)
    for a, b in ((o, ot), (d, dt), (axis, at)):
        np.testing.assert_allclose(a, b.numpy(), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-12)
    # the first ray goes through the tile's first pixel
    np.testing.assert_allclose(d[0] / axis[0], c2w[:3, :3] @ camera_directions(k, tile)[0, 0], atol=1e-12)
    aabb = np.array([[-1.0, 0.0, -1.0], [1.0, 2.0, 1.0]])
    near, far = ray_aabb(o, d, aabb, 0.1)
    nt, ft = ray_aabb(ot, dt, torch.tensor(aabb), 0.1)
    np.testing.assert_allclose(near, nt.numpy(), atol=1e-12)
    np.testing.assert_allclose(far, ft.numpy(), atol=1e-12)
    assert (far > near).any() and (far >= near).all()
