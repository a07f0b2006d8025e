"""Files that are whole or absent: written beside their place, then moved in at once.

    with replacing(directory / "model.safetensors") as tmp:
        save_file(tensors, str(tmp))            # a stop here leaves the old file (or none)
    write_text(directory / "config.json", text)

The temporary sibling is hidden (`.NAME.tmp-PID`, so two processes never share one), and
`os.replace` moves it in atomically on the same file system: a reader sees the old file or the
new one, never half of one. On an error the temporary file is removed and the target untouched.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
from collections.abc import Iterator


@contextlib.contextmanager
def replacing(path: str | os.PathLike[str]) -> Iterator[pathlib.Path]:
    """A temporary path to write `path`'s new content to; it replaces `path` when the block ends."""
    path = pathlib.Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)  # only there when the block failed


def write_text(path: str | os.PathLike[str], text: str) -> None:
    with replacing(path) as tmp:
        tmp.write_text(text, "utf-8")


def write_bytes(path: str | os.PathLike[str], data: bytes, fsync: bool = False) -> None:
    """`fsync`: on disk before it is moved in (an episode must survive a power cut whole or not at all)."""
    with replacing(path) as tmp:
        with open(tmp, "wb") as file:
            file.write(data)
            if fsync:
                file.flush()
                os.fsync(file.fileno())
