"""SAC's hyper-parameters, torch-free: `vlc-actor --help` reads them without loading torch."""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class SACConfig:
    """SAC hyper-parameters (paper: 3 x 400 hidden units; CleanRL defaults otherwise)."""

    hidden: tuple[int, ...] = (400, 400, 400)
    """Hidden layer widths of the actor and of each Q-network."""
    gamma: float = 0.99
    """Discount."""
    tau: float = 0.005
    """Target network smoothing."""
    batch_size: int = 256
    """Transitions per update."""
    policy_lr: float = 3e-4
    """Actor learning rate (Adam)."""
    q_lr: float = 1e-3
    """Q-network learning rate (Adam)."""
    policy_frequency: int = 2
    """Update the actor (that many times) every this many Q-network updates."""
    alpha: float = 0.2
    """Entropy coefficient when not tuned."""
    autotune: bool = True
    """Tune the entropy coefficient towards -|A| entropy."""
    update_every: int = 1
    """One gradient update every this many env steps (update-to-data ratio 1/k; the paper's 1)."""
    bf16: bool = False
    """Run the networks' matmuls in bfloat16 (autocast; losses and weights stay float32). Fast only on
    CPUs with bf16 units (amx_bf16 or avx512_bf16 in lscpu) or a GPU; elsewhere many times slower."""

    def __post_init__(self) -> None:
        if self.update_every < 1 or self.policy_frequency < 1 or self.batch_size < 1 or not self.hidden:
            raise ValueError(
                "--sac.update-every, --sac.policy-frequency, --sac.batch-size must be >= 1, --sac.hidden non-empty"
            )


# CPU flags (Linux /proc/cpuinfo) of units that run bfloat16 matmuls natively.
BF16_CPU_FLAGS = ("amx_bf16", "avx512_bf16")


def cpu_has_bf16_units(cpuinfo: str | None = None) -> bool | None:
    """Whether this CPU runs bfloat16 matmuls in hardware; None where /proc/cpuinfo cannot tell.
    Without them `--sac.bf16` is emulated: 13x slower than float32 on an AMD EPYC (BENCHMARKS.md)."""
    if cpuinfo is None:
        try:
            with open("/proc/cpuinfo") as file:
                cpuinfo = file.read()
        except OSError:
            return None
    flags = next((line.split(":", 1)[1].split() for line in cpuinfo.splitlines() if line.startswith("flags")), None)
    return None if flags is None else any(flag in flags for flag in BF16_CPU_FLAGS)
