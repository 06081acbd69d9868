"""Hybrid rendering: a trained scene with glTF assets composited into it.

Transmittance mode (the default): the GL pass gives each covered pixel the asset's
colour and axis depth; the NeRF ray is integrated only up to the asset's surface and
the transmittance left there shows the asset:

    C = sum_{t_i < t_asset} T_i a_i c_i  +  T(t_asset) * asset_rgb

so NeRF samples behind an asset are never evaluated, and a fuzzy NeRF surface (a
floor, a screen) blends with the asset instead of flickering in front of or behind it.
Depth-test mode is the paper's: render the NeRF fully and show the asset where its
depth is nearer than the NeRF's expected depth. It is kept for comparison.

A scene without assets, or a view with none of them in its frustum, does no GL pass.
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from .artifact import ArtifactError, read_manifest
from .assets.gltf import AssetError, Model, load
from .assets.placement import FILE as PLACEMENTS
from .assets.placement import Placement, read_placements
from .assets.raster import Draw, Rasteriser
from .camera import Intrinsics, Tile, tile_rays
from .nerf import checkpoint
from .nerf.render import render_infer

MODES = ("transmittance", "depth-test")


def file_stamp(path: Path) -> tuple | None:
    try:
        st = path.stat()
        return (st.st_mtime_ns, st.st_size, st.st_ino)
    except OSError:
        return None


def usable_alignment(m) -> np.ndarray:
    """scene_from_xr as a live change may bring it: refused unless a finite 4x4 with a positive scale."""
    m = np.asarray(m, dtype=np.float64)
    if m.shape != (4, 4) or not np.isfinite(m).all() or np.linalg.det(m[:3, :3]) <= 1e-12:
        raise ArtifactError("scene_from_xr is not a finite 4x4 transform with a positive scale")
    return m


class HybridScene:
    """A trained scene artifact plus its assets; renders any camera, tile and scene time."""

    def __init__(self, scene: Path, device: str = "cpu", placements: list[Placement] | None = None, log=None):
        self.scene = Path(scene)
        self.log = log or (lambda s: print(s, file=sys.stderr, flush=True))
        self._stamps = self.stamps()  # before reading: a rewrite meanwhile is taken up at the next look
        self.manifest = read_manifest(self.scene)
        self.field, self.sampler, self.rcfg, _ = checkpoint.load(self.scene / "model.pt", device)
        self.dev = torch.device(device)
        self.assets: dict[str, tuple[Placement, Model]] = {}
        self.errors: dict[str, str] = {}  # assets that could not be loaded: the scene renders without them
        self._model_stamps: dict[str, tuple | None] = {}  # each loaded model's file as it was when loaded
        self._raster: Rasteriser | None = None  # created on the first frame that has an asset in view
        for p in read_placements(self.scene) if placements is None else placements:
            self.add(p)

    # -- live changes --------------------------------------------------------------------------------
    def stamps(self) -> dict[str, tuple | None]:
        return {name: file_stamp(self.scene / name) for name in ("scene.json", PLACEMENTS)}

    def refresh(self) -> list[str]:
        """Take up a scene.json or an asset list rewritten while the scene is shown (`instantxr align` or a
        Scene's spec.alignment; `asset add/sync` or its assets): the new alignment and layout from the next
        frame on, the field kept (new poses retrain it, and a retrained scene is a new session). A file that
        cannot be read keeps what was shown, said once per change. -> the files taken up"""
        now = self.stamps()
        changed = [name for name in now if now[name] != self._stamps[name]]
        self._stamps = now
        taken = []
        for name in changed:
            try:
                if name == "scene.json":
                    self.manifest.scene_from_xr = usable_alignment(read_manifest(self.scene).scene_from_xr)
                else:
                    self.replace_assets(read_placements(self.scene))
                taken.append(name)
            except Exception as e:  # noqa: BLE001 -- whatever is wrong with the file, the frame goes on as it was
                self.log(f"{self.scene / name} changed but cannot be used; the scene keeps what it had: {e}")
        if taken:
            self.log(f"{', '.join(taken)} changed: taken up")
        return taken

    def replace_assets(self, placements: list[Placement]) -> None:
        """The assets exactly these: one whose placement or model file changed is loaded again (a model may be
        replaced under its old name), the rest are kept as loaded; one that fails to load keeps its model."""
        for name in set(self.assets) - {p.name for p in placements}:
            self.remove(name)
        for p in placements:
            old = self.assets.get(p.name)
            if old is None or old[0] != p or self._model_stamps.get(p.name) != file_stamp(p.path(self.scene)):
                self.add(p)

    # -- assets --------------------------------------------------------------------------------------
    def add(self, placement: Placement) -> bool:
        """Load and place an asset; a bad model is reported and left out, never fatal."""
        try:
            model = load(placement.path(self.scene), placement.name)
        except AssetError as e:
            self.errors[placement.name] = str(e)
            self.log(f"asset {placement.name!r} left out: {e}")
            return False
        self.remove(placement.name)
        self.assets[placement.name] = (placement, model)
        self._model_stamps[placement.name] = file_stamp(placement.path(self.scene))
        self.errors.pop(placement.name, None)
        return True

    def remove(self, name: str) -> None:
        old = self.assets.pop(name, None)
        if old is not None and self._raster is not None:
            self._raster.forget(old[1])

    def move(self, name: str, translation=None, rotation=None, scale=None) -> None:
        """Move an asset live (XR metres, quaternion x y z w, scale)."""
        if name not in self.assets:
            raise ArtifactError(f"no asset named {name!r}")
        p, model = self.assets[name]
        changes = {k: v for k, v in (("translation", translation), ("rotation", rotation), ("scale", scale))
                   if v is not None}
        self.assets[name] = (replace(p, **changes), model)

    def draws(self, scene_time: float) -> list[Draw]:
        s = self.manifest.scene_from_xr
        return [Draw(m, s @ p.xr_from_model(), scene_time) for p, m in self.assets.values()]

    # -- frames --------------------------------------------------------------------------------------
    def draw_assets(self, k: Intrinsics, c2w: np.ndarray, scene_time: float = 0.0, tile: Tile | None = None):
        """The GL pass alone: the assets' Layer for this view, or None (no asset, or none in view)."""
        if not self.assets:
            return None
        if self._raster is None:
            self._raster = Rasteriser()
        return self._raster.draw(self.draws(scene_time), k, np.asarray(c2w, np.float64), tile, up=self.manifest.up)

    @torch.no_grad()
    def render(self, k: Intrinsics, c2w: np.ndarray, scene_time: float = 0.0, tile: Tile | None = None,
               mode: str = "transmittance", white_bg: bool = False) -> dict:
        """rgb [h, w, 3] float in [0, 1], depth [h, w] along the axis (scene units), opacity [h, w],
        asset_weight [h, w] (how much of each pixel the assets make up) and timings/sample counts."""
        t = tile or Tile.full(k)
        t0 = time.perf_counter()
        layer = self.draw_assets(k, c2w, scene_time, tile)
        t1 = time.perf_counter()
        out = self.composite(k, c2w, layer, tile, mode=mode, white_bg=white_bg)
        t2 = time.perf_counter()
        shape = (t.h, t.w)
        asset_depth = layer.depth if layer is not None else np.full(shape, np.inf, np.float32)
        return {"rgb": out["rgb"].reshape(*shape, 3), "depth": out["depth"].reshape(shape),
                "opacity": out["opacity"].reshape(shape), "asset_weight": out["asset_weight"].reshape(shape),
                "asset_depth": torch.from_numpy(asset_depth), "samples": out["samples"], "gl_pass": layer is not None,
                "gl_ms": (t1 - t0) * 1e3, "nerf_ms": (t2 - t1) * 1e3}

    @torch.no_grad()
    def composite(self, k: Intrinsics, c2w: np.ndarray, layer, tile: Tile | None = None, pixels=None,
                  mode: str = "transmittance", white_bg: bool = False) -> dict:
        """The NeRF through the pixels `pixels` (flat indices into the tile, None: all of it), composited with
        the assets' layer (draw_assets; None: no asset in view): rgb [m, 3], axis depth [m], opacity [m],
        asset_weight [m] and the samples spent."""
        if mode not in MODES:
            raise ArtifactError(f"composite mode {mode!r}: expected one of {', '.join(MODES)}")
        o, d, axis = tile_rays(k, torch.as_tensor(np.asarray(c2w), dtype=torch.float32, device=self.dev), tile)
        if pixels is not None:
            o, d, axis = o[pixels], d[pixels], axis[pixels]
        n = o.shape[0]
        bg = torch.full((1, 3), 1.0 if white_bg else 0.0, device=self.dev)
        self.field.eval()
        if layer is None:
            out = render_infer(self.field, self.sampler, o, d, self.rcfg, bg)
            rgb, depth, opacity, weight = out.rgb, out.depth * axis, out.opacity, torch.zeros(n, device=self.dev)
        else:
            def pick(a):
                return a if pixels is None else a[pixels]

            cov = pick(torch.from_numpy(layer.alpha.reshape(-1) > 0).to(self.dev))
            a_rgb = pick(torch.from_numpy(layer.rgb.reshape(-1, 3)).to(self.dev))
            a_depth = pick(torch.from_numpy(layer.depth.reshape(-1)).to(self.dev))  # axis depth, inf uncovered
            if mode == "transmittance":
                t_asset = a_depth / axis  # along the ray; inf where no asset, so those rays run their full length
                out = render_infer(self.field, self.sampler, o, d, self.rcfg, torch.where(cov[:, None], a_rgb, bg),
                                   t_max=t_asset)
                weight = (1 - out.opacity) * cov
                # Expected depth over NeRF and asset together: the NeRF part given its opacity, plus the asset.
                t_sum = out.depth * out.opacity + weight * torch.where(cov, t_asset, 0.0)
                opacity = out.opacity + weight
                rgb, depth = out.rgb, t_sum / opacity.clamp(min=1e-6) * axis
            else:
                out = render_infer(self.field, self.sampler, o, d, self.rcfg, bg)
                nerf_depth = torch.where(out.opacity > 0.5, out.depth * axis, torch.inf)
                show = cov & (a_depth < nerf_depth)
                weight = show.float()
                rgb = torch.where(show[:, None], a_rgb, out.rgb)
                depth = torch.where(show, a_depth, out.depth * axis)
                opacity = torch.where(show, 1.0, out.opacity)
        return {"rgb": rgb.clamp(0, 1).cpu(), "depth": depth.cpu(), "opacity": opacity.cpu(),
                "asset_weight": weight.cpu(), "samples": out.n_samples}


def wrong_occluder_fraction(frame: dict, true_depth: np.ndarray) -> float:
    """Of the pixels an asset covers, the fraction where the composite shows the wrong one in front.

    The truth is the scene's real depth (known for the built-in scene): the asset belongs
    in front where it is nearer. A pixel "shows the asset" when the asset makes up most of it.
    """
    a_depth = frame["asset_depth"].numpy()
    covered = np.isfinite(a_depth)
    if not covered.any():
        return 0.0
    truth = a_depth[covered] < true_depth[covered]
    shown = frame["asset_weight"].numpy()[covered] > 0.5
    return float(np.mean(truth != shown))
