"""vlc-server: the critic on the bus (app.py), its wire checks (wire.py) and its CLI (cli.py)."""

from vlc_service.server.app import Batching, CriticServer

__all__ = ["Batching", "CriticServer"]
