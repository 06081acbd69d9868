"""Image quality: PSNR and SSIM (Gaussian window 11, sigma 1.5, as in Wang et al. 2004)."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor


def psnr(a: Tensor, b: Tensor) -> float:
    """a, b [h, w, 3] in [0, 1]"""
    mse = F.mse_loss(a.float(), b.float()).item()
    return -10 * math.log10(max(mse, 1e-10))


def ssim(a: Tensor, b: Tensor) -> float:
    """a, b [h, w, 3] in [0, 1]"""
    x, y = (t.float().permute(2, 0, 1)[None] for t in (a, b))
    g = torch.exp(-((torch.arange(11, dtype=torch.float32) - 5) ** 2) / (2 * 1.5**2))
    g = (g / g.sum()).to(x.device)
    win = (g[:, None] * g[None, :]).expand(3, 1, 11, 11)

    def blur(t):
        return F.conv2d(t, win, groups=3)

    mx, my = blur(x), blur(y)
    sxx, syy, sxy = blur(x * x) - mx**2, blur(y * y) - my**2, blur(x * y) - mx * my
    c1, c2 = 0.01**2, 0.03**2
    s = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx**2 + my**2 + c1) * (sxx + syy + c2))
    return s.mean().item()
