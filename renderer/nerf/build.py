"""`make`'s build step: compile the fused CPU kernels and warm torch.compile's cache.

Both are once per machine: the extension lands in torch's extension cache and the
compiled MLP heads in inductor's cache, so no training run (or timed benchmark) pays
the ~35 s of a cold compile. Exits non-zero when the kernels cannot be built.
"""

from __future__ import annotations

import sys
import time

import torch

from . import kernels
from .field import RadianceField


def main() -> int:
    t0 = time.perf_counter()
    if kernels.cpu_ext() is None:
        return 1
    field = RadianceField(torch.tensor([[-1.0] * 3, [1.0] * 3])).compile()
    for n in (4096, 5000):  # two sizes: the dynamic-shape graph, not one specialised to a size
        x = torch.rand(n, 3) * 2 - 1
        d = torch.nn.functional.normalize(torch.randn(n, 3), dim=-1)
        sigma, rgb = field(x, d)
        (sigma.sum() + rgb.sum()).backward()
    print(f"kernels built and torch.compile cache warm ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
