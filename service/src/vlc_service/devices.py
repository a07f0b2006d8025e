"""A --device option as a torch.device, or an error a user can act on instead of torch's traceback."""

from __future__ import annotations

import torch


def torch_device(name: str | torch.device) -> torch.device:
    """`name` (cpu, cuda, cuda:N, ...) as a torch.device that this machine has.

    ValueError (an expected error for the commands: exit 2 with its message) when torch does not
    know the name, or when it names a CUDA device this torch cannot see."""
    try:
        device = torch.device(name)
    except RuntimeError as err:
        raise ValueError(f"--device {name!r} is not a torch device ({err}); use cpu, cuda or cuda:N") from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(
                f"--device {name}: this torch ({torch.__version__}, CUDA {torch.version.cuda}) sees no CUDA "
                "device here; use --device cpu"
            )
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ValueError(f"--device {name}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    return device
