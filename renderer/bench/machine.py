"""What a benchmark ran on, saved beside its figures."""

from __future__ import annotations

import os
import platform
import resource


def describe() -> dict:
    import torch

    from ..nerf import kernels

    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    info = {"cpu": cpu, "cores": os.cpu_count(), "torch": torch.__version__, "threads": torch.get_num_threads(),
            "fused_cpu_kernels": kernels.cpu_ext() is not None, "cuda": torch.cuda.is_available()}
    if torch.cuda.is_available():
        info["gpu"] = torch.cuda.get_device_name(0)
    return info


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def save_figure(fig, results: dict, path) -> None:
    """Title a benchmark's figure with the machine it ran on, and write it."""
    m = results["machine"]
    fig.suptitle(f"{m['cpu']} ({m['threads']} threads{', ' + m['gpu'] if m.get('gpu') else ''})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
