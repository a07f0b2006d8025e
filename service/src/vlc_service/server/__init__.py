"""vlc-server: the critic on the bus (app.py), its wire checks (wire.py) and its CLI (cli.py).

`CriticServer` loads on first use, so that `vlc-server --help` (cli.py) does not import torch.
"""

from vlc_service.settings import Batching

__all__ = ["Batching", "CriticServer"]


def __getattr__(name: str):
    if name == "CriticServer":
        from vlc_service.server.app import CriticServer

        return CriticServer
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
