"""Training a radiance field from a scene artifact's posed photos.

One step: sample random pixels of the training views, march their rays through the
occupancy grid, render, Huber loss to the photo (RGBA photos are composited on a
random background so the field learns empty space), Adam. The occupancy grid is
refreshed every few steps. Stops at the first of: step budget, time budget,
target validation PSNR.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import torch
import torch.nn.functional as F

from ..artifact import ArtifactError, read_manifest
from . import checkpoint, proposal
from .data import gt_on_white, load_views
from .field import Appearance, FieldConfig, RadianceField
from .metrics import psnr
from .occupancy import OccupancyGrid
from .proposal import ProposalConfig, ProposalNet
from .render import RenderConfig, render_infer, render_train, step_size


@dataclass
class TrainConfig:
    max_steps: int = 20000  # step budget (total, a resumed run included)
    max_seconds: float = math.inf  # training-time budget (validation excluded)
    target_psnr: float = math.inf  # stop once validation PSNR reaches this
    seed: int = 0
    lr: float = 2e-2
    lr_final: float = 3e-3  # at the end of the budget (exponential decay); lego 5 min: 28.87 dB, 28.32 at 3e-4
    target_samples: int = 1 << 14  # field samples per step; the ray batch adapts to it (16k: best PSNR at 90 s)
    init_rays: int = 256
    max_rays: int = 1 << 14
    grid_res: int = 64  # occupancy grid cells per side
    grid_every: int = 16  # steps between occupancy updates
    grid_warmup: int = 256  # steps during which every cell is refreshed
    distortion_weight: float = 0.0  # weight of mip-NeRF 360's distortion loss (against fog and floaters)
    sparsity_weight: float = 0.0  # weight of the mean opacity of one step at random points of the box (air)
    # Photos without alpha saw a surface at every pixel, which a white background lets the field fake with
    # transparency (the room: a fifth of its pixels over 90% opaque after 1500 steps, fog in front of its walls).
    # opaque_weight weighs the light of such a ray that passes all it meets beyond opaque_from camera spreads
    # of its camera (a screen just in front of each camera would satisfy a plain opacity target), from step
    # opaque_after on (forced from the start, it builds fog anyway: 135 samples per ray). near_gradient: the
    # radius, in camera spreads, within which a sample's gradient is scaled by its squared distance
    # (render_train). With surfaces opaque, a cell of 5% opacity a step is kept, where fog of 1% was before.
    # bench-occupancy measures each; 0 turns one off.
    opaque_weight: float = 0.05
    opaque_after: int = 300
    opaque_from: float = 0.25
    near_gradient: float = 0.5
    grid_threshold: float = 0.05  # a cell is occupied when one step through it is this opaque (occupancy.py)
    grid_decay: float = 0.95  # each refresh keeps this much of a cell's density estimate
    render_grid_factor: int = 2  # the model renders with a grid this much finer, baked at the end (occupancy.py)
    # Where a ray's samples go: "grid", the occupancy grid (what a ray crosses of occupied cells, until opaque),
    # or "proposal", a small density network's (proposal.py: a fixed number per ray, around what it meets).
    # bench-proposal measures both. The proposal has its own loss; distortion_weight applies to the grid only.
    sampler: str = "grid"
    proposal: ProposalConfig = dataclasses.field(default_factory=ProposalConfig)
    appearance: int = 0  # dimensions of each photo's learned appearance (exposure, white balance); 0: none
    val_every: float = 20.0  # seconds of training between validations
    val_views: int = 4  # held-out views validation draws its pixels from
    val_rays: int = 4096  # fixed random pixels of those views: PSNR estimate at a fraction of a full render
    max_side: int | None = None  # train on photos resized to this longest side
    device: str = "auto"
    compile: bool = True  # torch.compile the MLP heads (measured faster on CPU; see RadianceField.compile)
    log_every: float = 2.0  # seconds between progress lines
    field: FieldConfig = dataclasses.field(default_factory=FieldConfig)
    render: RenderConfig = dataclasses.field(default_factory=RenderConfig)


@dataclass
class TrainResult:
    steps: int
    train_seconds: float
    val_psnr: float
    stop_reason: str
    curve: list = field(default_factory=list)  # [{"step", "seconds", "val_psnr"}]
    samples_per_ray: float = 0.0


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


class Trainer:
    def __init__(self, scene: Path, cfg: TrainConfig, resume: bool = False):
        self.scene, self.cfg = Path(scene), cfg
        self.dev = pick_device(cfg.device)
        torch.manual_seed(cfg.seed)
        self.gen = torch.Generator(device=self.dev).manual_seed(cfg.seed)
        manifest = read_manifest(self.scene)
        self.train_views = load_views(self.scene, "train", cfg.max_side).to(self.dev)
        self.val_views = load_views(self.scene, "val", cfg.max_side, cfg.val_views).to(self.dev)
        self.val_rays = self._val_rays()
        aabb = torch.tensor(manifest.aabb, dtype=torch.float32)
        field_cfg = dataclasses.replace(cfg.field, contract=manifest.unbounded)  # the scene says, not the trainer
        self.field = RadianceField(aabb, field_cfg).to(self.dev)
        if cfg.compile:
            self.field.compile()
        self.grid = OccupancyGrid(aabb, cfg.grid_res, cfg.grid_threshold, cfg.grid_decay,
                                  contract=manifest.unbounded).to(self.dev)
        self.look = Appearance(len(self.train_views), cfg.appearance, cfg.field.hidden).to(self.dev) \
            if cfg.appearance else None
        if cfg.sampler not in ("grid", "proposal"):
            raise ValueError(f"sampler {cfg.sampler!r}: expected grid or proposal")
        self.proposal = ProposalNet(aabb, manifest.unbounded, cfg.proposal).to(self.dev) \
            if cfg.sampler == "proposal" else None
        grid_params = [self.field.grid.table] + ([self.proposal.grid.table] if self.proposal else [])
        mlp_params = [p for n, p in self.field.named_parameters() if not n.startswith("grid.")]
        mlp_params += list(self.look.parameters()) if self.look else []
        mlp_params += list(self.proposal.mlp.parameters()) if self.proposal else []
        self.opt = torch.optim.Adam(
            [{"params": grid_params, "weight_decay": 0.0}, {"params": mlp_params, "weight_decay": 1e-6}],
            lr=cfg.lr, betas=(0.9, 0.99), eps=1e-15,
        )
        self.spread = camera_spread(self.train_views.c2w[:, :3, 3])
        self.step, self.train_seconds, self.n_rays = 0, 0.0, cfg.init_rays
        self.render_grid: OccupancyGrid | None = None  # baked when a run ends; None while training goes on
        self.bake_seconds = 0.0
        self.curve: list[dict] = []
        self.model_path = self.scene / "model.pt"
        if resume and self.model_path.exists():
            self._resume()
        self.inputs_sha256 = manifest.inputs_sha256

    def _resume(self) -> None:
        field, sampler, _, state = checkpoint.load(self.model_path, self.dev, bake=False)
        if isinstance(sampler, ProposalNet) != (self.proposal is not None):
            raise ArtifactError(f"{self.model_path}: trained with the {'grid' if self.proposal else 'proposal'} "
                                f"sampler; resume it with that one, or train afresh")
        self.field.load_state_dict(field.state_dict())
        if self.look is not None and "appearance" in state:
            self.look.load_state_dict(state["appearance"])
        if self.proposal is not None:
            self.proposal.load_state_dict(sampler.state_dict())
        else:
            self.grid = sampler
        self.opt.load_state_dict(state["optimizer"])
        self.step, self.train_seconds = state["step"], state["train_seconds"]
        self.curve = state.get("curve", [])
        self.gen.set_state(state["rng"])
        self.n_rays = state.get("n_rays", self.n_rays)

    # -- one step ---------------------------------------------------------------
    def _batch(self):
        v, n = self.train_views, self.n_rays
        idx = v.sample(n, self.gen)
        o, d, px = v.rays(idx)
        px = px.float() / 255.0
        look = self.look(v.view_of(idx)) if self.look is not None else None
        if px.shape[-1] == 4:
            # RGBA: a random background makes the field explain empty space as empty.
            bg = torch.rand(n, 3, device=self.dev, generator=self.gen)
            target = px[:, :3] * px[:, 3:] + bg * (1 - px[:, 3:])
        else:
            # Opaque photos: a fixed white background, as in evaluation. A random one here
            # drove the field to fog just past the near plane (lego composited to RGB: 9.3 dB
            # against 24.7 dB with white after 30 s; the room's depth error 0.78 against 0.43).
            bg, target = torch.ones(n, 3, device=self.dev), px
        return o, d, bg, target, look

    def _lr(self) -> float:
        cfg = self.cfg
        progress = self.step / cfg.max_steps
        if math.isfinite(cfg.max_seconds):
            progress = max(progress, self.train_seconds / cfg.max_seconds)
        warm = min(1.0, (self.step + 1) / 100)
        return warm * cfg.lr * (cfg.lr_final / cfg.lr) ** min(progress, 1.0)

    def train_step(self) -> dict:
        cfg = self.cfg
        self.render_grid = None  # stale from here on
        if self.step % cfg.grid_every == 0:
            self._refresh_grid()
        o, d, bg, target, look = self._batch()
        jitter = torch.rand(o.shape[0], device=self.dev, generator=self.gen)
        opaque = cfg.opaque_weight > 0 and self.step >= cfg.opaque_after and self.train_views.opaque
        with torch.autocast(self.dev.type, dtype=torch.bfloat16, enabled=self.dev.type == "cuda"):
            out, extra = self._render_batch(o, d, bg, jitter, look, cfg.opaque_from * self.spread if opaque else None)
        loss = F.smooth_l1_loss(out.rgb, target) + extra
        if out.distortion is not None:
            loss = loss + cfg.distortion_weight * out.distortion.mean()
        if out.opacity_beyond is not None:
            loss = loss + cfg.opaque_weight * (1 - out.opacity_beyond).clamp(min=0).mean()
        if cfg.sparsity_weight > 0:
            loss = loss + cfg.sparsity_weight * self._air_opacity(o.shape[0])
        for g in self.opt.param_groups:
            g["lr"] = self._lr()
        self.opt.zero_grad(set_to_none=True)
        if out.n_samples:
            loss.backward()
            self.opt.step()
        # Keep the samples per step near the target: more rays as empty space is skipped. A sample found
        # invisible by the density-only pass costs about a quarter of a rendered one.
        spr = max((out.n_samples + 0.25 * max(out.marched - out.n_samples, 0)) / o.shape[0], 1.0)
        self.n_rays = int(min(max(cfg.target_samples / spr, 64), cfg.max_rays))
        self.step += 1
        mse = F.mse_loss(out.rgb.detach(), target).item()
        return {"loss": loss.item(), "psnr": -10 * math.log10(max(mse, 1e-10)), "rays": o.shape[0], "spr": spr}

    def _refresh_grid(self) -> None:
        if self.proposal is not None:
            return  # the proposal samples; the grid is never used
        frac = 1.0 if self.step < self.cfg.grid_warmup else 0.25
        self.grid.update(self.field.density, step_size(self.field.aabb, self.cfg.render), frac, self.gen)

    def _render_batch(self, o, d, bg, jitter, look, beyond):
        """The batch's rays rendered for the loss, and any loss the sampler adds of its own (the proposal's)."""
        cfg = self.cfg
        if self.proposal is not None:
            out, inter = proposal.render(self.field, self.proposal, o, d, cfg.render, bg, jitter, look,
                                         cfg.near_gradient * self.spread, beyond,
                                         power=proposal.anneal(cfg.proposal, self.step))
            return out, self.proposal.cfg.weight * inter.mean()
        out = render_train(self.field, self.grid, o, d, cfg.render, bg, jitter, cfg.distortion_weight > 0, look,
                           cfg.near_gradient * self.spread, beyond)
        return out, 0.0

    def _bake_rng(self) -> torch.Generator:
        """Its own stream: a bake between runs leaves training's random numbers as they were (a run resumed from
        a finished one draws what one longer run would have)."""
        return torch.Generator(device=self.dev).manual_seed(self.cfg.seed + 2)

    def _air_opacity(self, n: int):
        """The mean opacity of one marching step at n random points of the box: what fog costs. The photos pull
        density up where they need it; this pulls it down everywhere else."""
        from . import space

        u = torch.rand(n, 3, device=self.dev, generator=self.gen)
        sigma = self.field.density(space.from_unit(u, self.field.aabb, self.field.cfg.contract))
        return (1 - torch.exp(-sigma.float() * step_size(self.field.aabb, self.cfg.render))).mean()

    def _val_rays(self):
        """A fixed random subset of held-out pixels: rays and their colours on white."""
        v = self.val_views
        g = torch.Generator(device=self.dev).manual_seed(self.cfg.seed + 1)
        o, d, px = v.rays(v.sample(self.cfg.val_rays, g))
        return o, d, gt_on_white(px)

    @torch.no_grad()
    def validate(self) -> float:
        """PSNR on the fixed held-out pixels (white background)."""
        o, d, target = self.val_rays
        self.field.eval()
        with self.baked():
            out = self.render_infer(o, d, torch.ones(1, 3, device=self.dev))
        return psnr(out.rgb.clamp(0, 1), target)

    def render_infer(self, o, d, bg):
        """Rays rendered as the trained model renders them."""
        return render_infer(self.field, self.sampler, o, d, self.cfg.render, bg)

    @property
    def sampler(self) -> OccupancyGrid | ProposalNet:
        """What the model renders with: the proposal, or the finer grid once a run has ended, else training's."""
        if self.proposal is not None:
            return self.proposal
        return self.grid if self.render_grid is None else self.render_grid

    def bake_render_grid(self) -> None:
        if self.cfg.render_grid_factor > 1 and self.proposal is None:
            t0 = time.perf_counter()
            self.field.eval()
            self.render_grid = self.grid.refined(self.field.density, step_size(self.field.aabb, self.cfg.render),
                                                 self.cfg.render_grid_factor, generator=self._bake_rng())
            self.bake_seconds = time.perf_counter() - t0

    @contextlib.contextmanager
    def baked(self):
        """The field as it is saved: the most typical photo's look in the first colour layer's bias (a new view
        has no photo of its own)."""
        if self.look is None:
            yield
            return
        bias = self.field.colour_mlp[0].bias
        trained = bias.detach().clone()
        with torch.no_grad():
            bias += self.look.typical_look()
        try:
            yield
        finally:
            with torch.no_grad():
                bias.copy_(trained)  # exactly as it was: adding and subtracting would drift a little each time

    # -- the loop ---------------------------------------------------------------
    stop_requested = False  # set (from a signal handler) to end the run at the next step, saved

    def run(self, on_progress: Callable[[str], None] | None = None,
            milestones: list[float] | None = None, on_milestone=None,
            checkpoint_every: float = math.inf, until: int | None = None) -> TrainResult:
        """Train until a budget or the target is reached. Every `checkpoint_every` seconds the model is saved
        (a preempted pod loses at most that much), and a stop request ends the run at once, saved. until: stop at
        this step, on the schedule of the whole budget (a benchmark scores a run part way through it)."""
        cfg = self.cfg
        last_save = time.perf_counter()
        log = on_progress or (lambda s: print(s, file=sys.stderr, flush=True))
        milestones = sorted(milestones or [])
        self.field.train()
        last_val = time.perf_counter()
        last_log = -math.inf  # the first step is reported at once
        val_psnr, stop, spr_sum, n = float("nan"), "steps", 0.0, 0
        last = min(cfg.max_steps, until or cfg.max_steps)
        while True:
            if self.stop_requested:
                stop = "interrupted"
                break
            if self.step >= last:
                stop = "steps"
                break
            if self.train_seconds >= cfg.max_seconds:
                stop = "time"
                break
            t0 = time.perf_counter()
            stats = self.train_step()
            self.train_seconds += time.perf_counter() - t0
            spr_sum, n = spr_sum + stats["spr"], n + 1
            while milestones and self.train_seconds >= milestones[0]:
                on_milestone(milestones.pop(0), self)
            now = time.perf_counter()
            if now - last_val >= cfg.val_every or self.step == cfg.max_steps:
                val_psnr = self.validate()
                self.field.train()
                self.curve.append({"step": self.step, "seconds": round(self.train_seconds, 3), "val_psnr": val_psnr})
                last_val = time.perf_counter()
                if val_psnr >= cfg.target_psnr:
                    stop = "target_psnr"
                    break
            if now - last_log >= cfg.log_every:
                log(self._progress_line(stats, val_psnr))
                last_log = now
            if now - last_save >= checkpoint_every:
                self.save()
                last_save = time.perf_counter()
        if stop == "interrupted":
            self.save()
            return TrainResult(self.step, self.train_seconds, val_psnr, stop, self.curve, spr_sum / max(n, 1))
        self.bake_render_grid()
        if self.render_grid is not None or not self.curve or self.curve[-1]["step"] != self.step:
            val_psnr = self.validate()  # the model as saved: with the grid it renders with
            if self.curve and self.curve[-1]["step"] == self.step:
                self.curve.pop()
            self.curve.append({"step": self.step, "seconds": round(self.train_seconds, 3), "val_psnr": val_psnr})
        return TrainResult(self.step, self.train_seconds, val_psnr, stop, self.curve, spr_sum / max(n, 1))

    def seconds_left(self) -> float:
        """Until the first budget (steps or time) runs out, at the pace so far."""
        cfg = self.cfg
        left = [(cfg.max_steps - self.step) * self.train_seconds / max(self.step, 1)]
        if math.isfinite(cfg.max_seconds):
            left.append(cfg.max_seconds - self.train_seconds)
        return max(min(left), 0.0)

    def progress(self) -> dict:
        """How far the run is (read from another thread: plain numbers, each read whole)."""
        curve = self.curve[-1:]
        psnr = curve[0]["val_psnr"] if curve else float("nan")
        return {"step": self.step, "steps": self.cfg.max_steps, "val_psnr": psnr if math.isfinite(psnr) else None,
                "seconds": round(self.train_seconds, 1), "seconds_left": round(self.seconds_left(), 1)}

    def _progress_line(self, s: dict, val_psnr: float) -> str:
        cfg = self.cfg
        return (f"step {self.step:6d}/{cfg.max_steps}  loss {s['loss']:.5f}  psnr {s['psnr']:5.2f}"
                f"  val {val_psnr:5.2f}  rays {s['rays']:5d}  samples/ray {s['spr']:6.1f}"
                f"  {self.train_seconds:6.1f}s  left {self.seconds_left():6.1f}s")

    def save(self) -> None:
        look = {"appearance": {k: v.cpu() for k, v in self.look.state_dict().items()}} if self.look else {}
        baked = {} if self.render_grid is None else {"render_grid": self.render_grid.state_dict()}
        baked |= {} if self.proposal is None else {"proposal": self.proposal.state()}
        checkpoint.save(self.model_path, self.field, self.grid, self.cfg.render, **look, **baked,
                        step=self.step, train_seconds=self.train_seconds, optimizer=self.opt.state_dict(),
                        rng=self.gen.get_state(), n_rays=self.n_rays, curve=self.curve,
                        inputs_sha256=self.inputs_sha256, train_config=json.loads(config_json(self.cfg)))


def camera_spread(positions: torch.Tensor) -> float:
    """The median distance of the cameras from their centre: the scale of a capture, in scene units (1 for a
    single camera)."""
    d = (positions - positions.mean(0)).norm(dim=1)
    return max(float(d.median()), 1e-3) if len(d) > 1 else 1.0


def config_json(cfg: TrainConfig) -> str:
    d = dataclasses.asdict(cfg)
    # Options added since models were first saved, left out at the values that mean what came before: a scene
    # trained then is still "already trained" and its interrupted run still resumes. contract is the scene's
    # (the trainer takes it from the manifest), never a training option.
    d["field"].pop("contract", None)
    for k, v in (("sparsity_weight", 0.0), ("grid_decay", 0.95), ("sampler", "grid")):
        if d[k] == v:
            d.pop(k)
    if "sampler" not in d:
        d.pop("proposal")
    if d["render"].get("train_early_stop") is None:
        d["render"].pop("train_early_stop", None)
    d["render"].pop("triton", None)  # how inference runs on a GPU, not what is trained
    return json.dumps({k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()})
