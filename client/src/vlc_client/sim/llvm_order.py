"""Triton's LLVM before Mesa's: loaded once, where the project makes its GL contexts.

PyPI's torch ships Triton, whose 500 MB library has LLVM linked in. Mesa's software renderer
(llvmpipe: what EGL gives on a machine without a GPU) loads the system's libLLVM. Once that
is in a process, loading Triton's library crashes in LLVM's static initialisers (a segfault, or
"LLVM ERROR: Option 'default' already exists"); in the other order both work. torch loads
Triton lazily (an optimiser's first step, torchvision, torch.compile), so a process that
renders and then trains (Stable-Baselines3's SAC, CleanRL's scripts, the project's own actors)
died at its first optimiser step. `FrameRenderer` calls `load_triton_first` before it makes
its context, so every import order works.

The library is loaded with ctypes, as a plain shared object: its initialisers run, Triton's
Python package is not imported (0.08 s and 66 MB of RSS, against 0.57 s and 90 MB for
`import triton`: BENCHMARKS.md, "Rendering beside torch"), and torch later finds it loaded.
"""

from __future__ import annotations

import ctypes
import functools
import importlib.util
import logging
import pathlib

log = logging.getLogger("vlc.sim")


def mapped_libraries() -> set[str]:
    """The shared objects mapped into this process (empty where /proc is not: not Linux)."""
    try:
        maps = pathlib.Path("/proc/self/maps").read_text()
    except OSError:
        return set()
    return {line.split()[-1] for line in maps.splitlines() if ".so" in line}


def llvm_libraries_loaded() -> list[str]:
    """The system libLLVM files mapped into this process (Mesa's, once a GL context exists)."""
    return sorted(path for path in mapped_libraries() if "/libLLVM" in path)


def triton_library() -> pathlib.Path | None:
    """Triton's compiled library, if Triton is installed (found without importing it)."""
    spec = importlib.util.find_spec("triton")
    if spec is None or spec.origin is None:
        return None
    path = pathlib.Path(spec.origin).parent / "_C" / "libtriton.so"
    return path if path.is_file() else None


@functools.cache
def load_triton_first() -> str:
    """Load Triton's library unless it is absent: "loaded" (now or before), "absent", or "late"
    when Mesa's LLVM is in the process already and Triton's is not (loading it now would crash
    here; it is left alone, with a warning: that process must not load Triton)."""
    library = triton_library()
    if library is None:
        return "absent"
    if str(library.resolve()) in {str(pathlib.Path(p).resolve()) for p in mapped_libraries()}:
        return "loaded"  # torch or the user loaded it first: the order that works
    mesa = llvm_libraries_loaded()
    if mesa:
        log.warning(
            "Mesa's LLVM (%s) was loaded before vlc_client made its first GL context: torch's "
            "Triton would crash this process if loaded now (an optimiser step can load it). "
            "Make the env before other renderers, or import triton first.",
            ", ".join(mesa),
        )
        return "late"
    ctypes.CDLL(str(library))  # RTLD_LOCAL: its initialisers run; its symbols stay its own
    return "loaded"
