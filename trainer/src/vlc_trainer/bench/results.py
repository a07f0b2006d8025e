"""Where a bench's results go besides its printed table: the JSON file of --json-out."""

from __future__ import annotations

import json
import pathlib
from typing import Any


def write_json(path: pathlib.Path | None, results: dict[str, Any]) -> None:
    """The results as JSON at `path`, when one is given (every bench's --json-out)."""
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(results, indent=2) + "\n")
