"""Contracted space and the step rule (nerf/space.py): exact where they must be, inverse of each other, and the
same in numpy and torch."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from instantxr.renderer.nerf import space

AABB = np.array([[-1.0, 0.0, -2.0], [3.0, 2.0, 2.0]])


def points(seed: int, n: int = 2000, spread: float = 50.0) -> np.ndarray:
    g = np.random.default_rng(seed)
    return g.standard_normal((n, 3)) * g.exponential(spread, (n, 1)) + AABB.mean(0)


def test_the_box_is_the_middle_half_of_the_cube_unchanged():
    x = np.random.default_rng(0).uniform(AABB[0], AABB[1], (500, 3))
    u = space.to_unit(x, AABB, contract=True)
    np.testing.assert_allclose(u, 0.25 + 0.5 * space.to_unit(x, AABB, contract=False), atol=1e-12)


@given(seed=st.integers(0, 10_000))
def test_all_space_lands_in_the_cube_and_comes_back(seed):
    x = points(seed)
    u = space.to_unit(x, AABB, contract=True)
    assert (u >= 0).all() and (u <= 1).all()
    back = space.from_unit(u, AABB, contract=True, max_radius=1e9)
    np.testing.assert_allclose(back, x, rtol=1e-6, atol=1e-6)


def test_contraction_keeps_order_along_a_ray_out_of_the_box():
    """Farther along a ray is farther out in the cube: the shell is a squeeze, not a fold."""
    t = np.linspace(0, 1e4, 20001)[:, None]
    x = AABB.mean(0) + t * np.array([[0.3, -0.5, 0.8]])
    u = space.to_unit(x, AABB, contract=True) - 0.5
    r = np.abs(u).max(-1)
    assert (np.diff(r) >= 0).all() and r[-1] < 0.5


def test_numpy_and_torch_agree():
    x = points(1)
    for contract in (False, True):
        a = space.to_unit(x, AABB, contract)
        b = space.to_unit(torch.tensor(x), torch.tensor(AABB), contract).numpy()
        np.testing.assert_allclose(a, b, atol=1e-12)
        np.testing.assert_allclose(space.from_unit(a, AABB, contract),
                                   space.from_unit(torch.tensor(a), torch.tensor(AABB), contract).numpy(), atol=1e-9)


@pytest.mark.parametrize("grow_after", [math.inf, 256.0, 7.0])
def test_step_rule_is_continuous_increasing_and_inverted(grow_after):
    s = np.linspace(-0.5, 3000, 60001)
    tau = space.tau_at(s, 0.01, grow_after)
    assert (np.diff(tau) > 0).all()
    np.testing.assert_allclose(space.s_at(tau, 0.01, grow_after), s, rtol=1e-9, atol=1e-9)
    # Steps never shrink, and grow by at most 1/grow_after each: no jump at the knee.
    dt = np.diff(tau)
    assert (np.diff(dt) > -1e-12).all()
    assert (dt[1:] / dt[:-1] <= 1 + 1.01 * (s[1] - s[0]) / grow_after + 1e-9).all()
    if math.isinf(grow_after):
        np.testing.assert_allclose(tau, s * 0.01)


def test_far_plane_is_reached_in_a_bounded_number_of_steps():
    """An unbounded scene's ray crosses 32 box diagonals in about 1300 steps, not 16000 uniform ones."""
    dt = float(np.linalg.norm(AABB[1] - AABB[0])) / 512
    steps = space.s_at(space.far_plane(AABB), dt, space.grows(True))
    assert 1000 < steps < 1500
    assert space.s_at(space.far_plane(AABB), dt, space.grows(False)) == pytest.approx(512 * 32)


def test_options_added_for_contraction_leave_old_artifacts_and_models_current():
    """A scene reconstructed and trained before `unbounded` existed is not remade or retrained: the options are
    hashed as they were unless one is given."""
    import json

    from instantxr.renderer.nerf.train import TrainConfig, config_json
    from instantxr.renderer.reconstruct import ReconstructOptions, options_json

    assert "unbounded" not in json.loads(options_json(ReconstructOptions()))
    assert json.loads(options_json(ReconstructOptions(unbounded=True)))["unbounded"] is True
    cfg = json.loads(config_json(TrainConfig()))
    assert "contract" not in cfg["field"] and "train_early_stop" not in cfg["render"]
    assert "triton" not in cfg["render"]  # an inference option: a model trained before it is still trained
    assert not {"sparsity_weight", "grid_decay"} & set(cfg)
    # The opaque prior changed what training makes (a foggy room before it): a model trained without it is
    # trained again.
    assert cfg["opaque_weight"] > 0 and cfg["grid_threshold"] == 0.05
