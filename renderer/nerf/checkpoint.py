"""The trained model file (SCENE/model.pt), versioned.

{"format": "instantxr.nerf", "version": 1, "field_config", "render_config",
 "aabb", "field" (state_dict), "grid" (occupancy state), "step", "train_seconds",
 "optimizer", "inputs_sha256", optionally "appearance" (per-photo codes: the most typical is added on load),
 "render_grid" (the finer occupancy grid baked when training ended: what the model renders with) and
 "proposal" (a proposal network, ProposalNet.state: what a model trained with one renders with, no grid)}
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import torch

from ..artifact import ArtifactError
from .field import Appearance, FieldConfig, RadianceField
from .occupancy import OccupancyGrid
from .proposal import ProposalNet
from .render import RenderConfig

FORMAT = "instantxr.nerf"
VERSION = 1


def save(path: Path, field: RadianceField, grid: OccupancyGrid, render_cfg: RenderConfig, **extra) -> None:
    state = {
        "format": FORMAT,
        "version": VERSION,
        "field_config": dataclasses.asdict(field.cfg),
        "render_config": dataclasses.asdict(render_cfg),
        "aabb": field.aabb.cpu(),
        "field": {k: v.cpu() for k, v in field.state_dict().items()},
        "grid": grid.state_dict(),
        **extra,
    }
    tmp = Path(path).with_name(f".{Path(path).name}.tmp{os.getpid()}")
    torch.save(state, tmp)
    os.replace(tmp, path)


def load(path: Path, device="cpu", bake: bool = True):
    """-> (field, sampler, render_cfg, state); the sampler (render.render_infer's) is the model's proposal
    network, or else its occupancy grid. bake: the model as it renders (the trainer resumes without): a
    model trained with per-photo appearance has the most typical photo's added to its first colour layer's bias,
    and the grid is the finer one baked when its training ended, where there is one."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError as e:
        raise ArtifactError(f"{path}: no trained model; run `instantxr train` first") from e
    except Exception as e:
        raise ArtifactError(f"{path}: unreadable model ({e})") from e
    if state.get("format") != FORMAT or state.get("version") != VERSION:
        raise ArtifactError(f"{path}: model format {state.get('format')!r} version {state.get('version')!r} "
                            f"is not supported (this build reads {FORMAT} version {VERSION})")
    field = RadianceField(state["aabb"], FieldConfig(**state["field_config"]))
    field.load_state_dict(state["field"])
    if bake and "appearance" in state:
        codes, proj = state["appearance"]["codes"], state["appearance"]["proj.weight"]
        look = Appearance(codes.shape[0], codes.shape[1], proj.shape[0])
        look.load_state_dict(state["appearance"])
        with torch.no_grad():
            field.colour_mlp[0].bias += look.typical_look()
    if "proposal" in state:
        try:
            sampler = ProposalNet.from_state(state["proposal"])
            if not torch.equal(sampler.aabb, field.aabb) or sampler.contract != field.cfg.contract:
                raise ValueError("its box or contraction is not the field's")
        except Exception as e:  # noqa: BLE001 -- whatever is wrong with the file, one line says so
            raise ArtifactError(f"{path}: its proposal network cannot be used ({e})") from e
    else:
        sampler = OccupancyGrid.from_state(state["render_grid" if bake and "render_grid" in state else "grid"])
    known = {f.name for f in dataclasses.fields(RenderConfig)}  # a model saved with a since-removed option loads
    rcfg = RenderConfig(**{k: v for k, v in state["render_config"].items() if k in known})
    return field.to(device).eval(), sampler.to(device), rcfg, state
