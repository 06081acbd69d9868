import os
from pathlib import Path

import pytest
from hypothesis import settings

settings.register_profile("ci", max_examples=60, deadline=None, derandomize=True)
settings.register_profile("dev", max_examples=30, deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "dev")

DATASETS = Path(__file__).resolve().parent.parent / "shared" / "datasets"

# Without a GPU the Triton kernels are tested in Triton's interpreter (renderer/tests/test_triton.py). The mode is
# read when a kernel is defined and must be set before anything imports triton (torch.compile may), so: here.
if not os.environ.get("TRITON_INTERPRET") and not os.path.exists("/dev/nvidia0"):
    os.environ["TRITON_INTERPRET"] = "1"


@pytest.fixture
def dataset():
    """dataset(name): the path of ../shared/datasets/name, or skip the test saying it is absent."""

    def find(name: str) -> Path:
        p = DATASETS / name
        if not p.exists():
            pytest.skip(f"{p} is absent (third-party data is read in place from ../shared/datasets)")
        return p

    return find


@pytest.fixture(scope="session")
def example_photos(tmp_path_factory) -> Path:
    """The built-in room: 24 views at 160x120 with ground-truth poses and depth."""
    from instantxr.renderer.example import write_example

    out = tmp_path_factory.mktemp("example")
    write_example(out, n_views=24, width=160, height=120)
    return out


@pytest.fixture(scope="session")
def example_scene(example_photos, tmp_path_factory) -> Path:
    from instantxr.renderer.reconstruct import reconstruct

    out = tmp_path_factory.mktemp("scene") / "room"
    reconstruct(example_photos, out)
    return out


@pytest.fixture(scope="session")
def trained_scene(example_scene) -> Path:
    """The room trained for a fixed step budget (deterministic, about a minute on 2 cores): 1500 steps, the
    opaque prior's 300 steps of warm-up and then enough for the fog in front of its walls to clear."""
    from instantxr.renderer.nerf.train import TrainConfig, Trainer

    t = Trainer(example_scene, TrainConfig(max_steps=1500, val_every=1e9, seed=0))
    t.result = t.run(on_progress=lambda s: None)
    t.save()
    return example_scene
