"""Where a bench's results go besides its printed table: the JSON file of --json-out."""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import Any

from vlc_client.atomic_files import write_text


def write_json(path: str | pathlib.Path | None, results: Any) -> None:
    """The results as JSON at `path`, when one is given (every bench's --json-out). Written beside it
    and renamed over it, so a bench stopped mid-write leaves the previous file whole."""
    if path:
        path = pathlib.Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text(path, json.dumps(results, indent=2) + "\n")


def config_json(config: Any) -> dict[str, Any]:
    """A bench's config (a dataclass) as plain JSON values (paths as strings), recorded with its results."""
    return json.loads(json.dumps(dataclasses.asdict(config), default=str))
