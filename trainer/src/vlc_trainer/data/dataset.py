"""A dataset directory: `dataset.json`, `manifest.jsonl`, and one file per episode.

    DIR/
      dataset.json            how the data was made: render spec, frame stride, seed, versions
      manifest.jsonl          one EpisodeRecord per line, appended after its file is complete
      episodes/<task>/<policy>-<index>.npz

An episode exists once its manifest line does: a file without a line (a crash between the
two) is redone on resume; a torn last line (a crash mid-append) is dropped on resume.
"""

from __future__ import annotations

import collections
import functools
import json
import os
import pathlib
from collections.abc import Iterable, Iterator
from typing import Any

from vlc_client.atomic_files import write_text
from vlc_client.render_spec import RenderSpec
from vlc_trainer.data.episode import DatasetError, EpisodeArrays, EpisodeRecord, read_episode, sha256_of

FORMAT = "vlc-episodes"
FORMAT_VERSION = 1
INFO_FILE = "dataset.json"
MANIFEST_FILE = "manifest.jsonl"


def read_info(root: pathlib.Path) -> dict[str, Any]:
    path = root / INFO_FILE
    if not path.is_file():
        raise DatasetError(f"{root} is not a VLC dataset: it has no {INFO_FILE}")
    try:
        info = json.loads(path.read_text("utf-8"))
    except (OSError, ValueError) as err:
        raise DatasetError(f"unreadable {path}: {err}") from err
    if info.get("format") != FORMAT or info.get("version") != FORMAT_VERSION:
        raise DatasetError(
            f"{path}: format {info.get('format')!r} v{info.get('version')!r}, expected {FORMAT!r} v{FORMAT_VERSION}"
        )
    return info


def render_of(root: pathlib.Path, info: dict[str, Any]) -> RenderSpec:
    """The render spec of a dataset's info; DatasetError naming its file when it is missing or bad."""
    try:
        return RenderSpec.from_dict(info["render"])
    except KeyError:
        raise DatasetError(f"{root / INFO_FILE} has no render spec") from None
    except (TypeError, ValueError) as err:
        raise DatasetError(f"{root / INFO_FILE}: bad render spec: {err}") from None


def read_manifest(root: pathlib.Path, drop_torn_tail: bool = False) -> list[EpisodeRecord]:
    """The manifest's records, later lines replacing earlier ones with the same id.

    A line that is not a record raises DatasetError naming its number; with
    `drop_torn_tail`, an unterminated last line (an interrupted append) is ignored instead.
    """
    path = root / MANIFEST_FILE
    if not path.exists():
        return []
    text = path.read_text("utf-8")
    lines = text.split("\n")
    torn = lines[-1] != ""  # a complete manifest ends with a newline
    records: dict[str, EpisodeRecord] = {}
    for number, line in enumerate(lines[:-1] if not torn else lines, start=1):
        if not line.strip():
            continue
        try:
            record = EpisodeRecord.from_dict(json.loads(line))
        except (ValueError, TypeError, DatasetError) as err:
            if torn and number == len(lines) and drop_torn_tail:
                break
            raise DatasetError(f"{path} line {number} is not an episode record: {err}") from err
        records[record.id] = record
    return list(records.values())


def generation_order(record: EpisodeRecord) -> tuple[str, int, int, str]:
    """vlc-datagen's plan order (`datagen.cli.plan`): task, scene, episode id."""
    return (record.task, record.scene_mt1_seed, record.scene_index, record.id)


class Dataset:
    """Read access to a dataset directory, as the trainer and evaluation use it.

    data = Dataset("data/mw50")
    for record in data.select(tasks=["reach-v3"], success=True):
        episode = data.load(record)  # frames (F, H, W, 3) uint8, ...
    """

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = pathlib.Path(root)
        self.info = read_info(self.root)
        # The manifest lists episodes as workers finished them; reading them in the order they
        # were planned makes training on a dataset independent of how many workers made it.
        self.records = sorted(read_manifest(self.root), key=generation_order)
        self._by_id = {r.id: r for r in self.records}

    def __len__(self) -> int:
        return len(self.records)

    def __iter__(self) -> Iterator[EpisodeRecord]:
        return iter(self.records)

    def __getitem__(self, episode_id: str) -> EpisodeRecord:
        try:
            return self._by_id[episode_id]
        except KeyError:
            raise KeyError(f"no episode {episode_id!r} in {self.root}") from None

    @property
    def tasks(self) -> list[str]:
        return sorted({r.task for r in self.records})

    @functools.cached_property
    def render(self) -> RenderSpec:
        """How its frames were rendered (dataset.json's render spec, checked once here)."""
        return render_of(self.root, self.info)

    def select(
        self,
        tasks: Iterable[str] | None = None,
        success: bool | None = None,
        policies: Iterable[str] | None = None,
    ) -> list[EpisodeRecord]:
        tasks = set(tasks) if tasks is not None else None
        policies = set(policies) if policies is not None else None
        return [
            r
            for r in self.records
            if (tasks is None or r.task in tasks)
            and (success is None or r.success == success)
            and (policies is None or r.policy in policies)
        ]

    def load(self, record: EpisodeRecord, verify: bool = False) -> EpisodeArrays:
        """The episode's arrays; `verify` also checks the file's sha256 against the manifest."""
        if self.info.get("frames") is False:
            raise DatasetError(
                f"{self.root} holds no frames, only the frozen tower features of its episodes ({self.info.get('created_by')}: "
                f"they never crossed the bus as pixels): train on it with the tower it was cached for "
                f"({self.info.get('feature_spec', {}).get('tower', {}).get('name')})"
            )
        path = self.root / record.file
        if verify and path.is_file() and record.sha256 and sha256_of(path) != record.sha256:
            raise DatasetError(f"episode file {path} does not match its manifest checksum (corrupted?)")
        return read_episode(path, record)

    def summary(self) -> dict[str, dict[str, int]]:
        """Per policy: episodes and successes."""
        counts: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
        for r in self.records:
            counts[r.policy]["episodes"] += 1
            counts[r.policy]["successes"] += int(r.success)
        return {policy: dict(c) for policy, c in sorted(counts.items())}


class DatasetWriter:
    """Creates or resumes a dataset directory and appends finished episodes to its manifest.

    `info` holds the settings that define the data (render spec, frame stride, seed, ...);
    resuming with different ones raises DatasetError naming them, and touches nothing.
    """

    def __init__(self, root: str | os.PathLike[str], info: dict[str, Any]) -> None:
        self.root = pathlib.Path(root)
        self.info = {"format": FORMAT, "version": FORMAT_VERSION, **info}
        self._check_writable()
        if (self.root / INFO_FILE).exists():
            self._check_same_settings(read_info(self.root))
        elif any(p.name != ".write-probe" for p in self.root.iterdir()):
            raise DatasetError(
                f"{self.root} exists, is not empty and is not a VLC dataset (no {INFO_FILE}); "
                "refusing to write into it: choose an empty or new directory"
            )
        else:
            write_text(self.root / INFO_FILE, json.dumps(self.info, indent=2, sort_keys=True) + "\n")
        self._mend_torn_tail()
        self.records = {r.id: r for r in read_manifest(self.root)}
        for stale in self.root.glob("episodes/**/.*.tmp-*"):  # half-written by an interrupted run
            stale.unlink()

    def _check_writable(self) -> None:
        probe = self.root / ".write-probe"
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as err:
            raise DatasetError(f"cannot write to output directory {self.root}: {err.strerror or err}") from err

    def _check_same_settings(self, existing: dict[str, Any]) -> None:
        changed = {
            k: (existing.get(k), v)
            for k, v in self.info.items()
            if k not in RESUMABLE_INFO_KEYS and existing.get(k) != v
        }
        if changed:
            raise DatasetError(
                f"{self.root} holds a dataset made with other settings ("
                + "; ".join(f"{k}: {a!r} there, {b!r} now" for k, (a, b) in changed.items())
                + "): rerun with the same settings to resume, or choose another output directory"
            )

    def _mend_torn_tail(self) -> None:
        path = self.root / MANIFEST_FILE
        if not path.exists():
            return
        text = path.read_text("utf-8")
        if not text or text.endswith("\n"):
            return
        head, _, tail = text.rpartition("\n")
        try:
            EpisodeRecord.from_dict(json.loads(tail))
            fixed = text + "\n"  # a complete line that only lacks its newline
        except (ValueError, TypeError, DatasetError):
            fixed = head + "\n" if head else ""
            print(f"warning: dropped an interrupted last line of {path}; that episode will be redone")
        write_text(path, fixed)

    def finished(self, episode_id: str) -> bool:
        """The episode is recorded and its file is intact. A damaged file is set aside as
        `<file>.corrupt` (never deleted) so that the episode is made again."""
        record = self.records.get(episode_id)
        if record is None:
            return False
        path = self.root / record.file
        if path.is_file() and sha256_of(path) == record.sha256:
            return True
        if path.exists():
            path.rename(path.with_name(path.name + ".corrupt"))
            print(f"warning: {path} does not match its manifest checksum; kept as {path.name}.corrupt, redoing it")
        else:
            print(f"warning: {path} is missing; redoing it")
        return False

    def append(self, record: EpisodeRecord) -> None:
        with open(self.root / MANIFEST_FILE, "a", encoding="utf-8") as f:
            f.write(record.to_json() + "\n")
            f.flush()
            os.fsync(f.fileno())
        self.records[record.id] = record


# Settings that may differ between a run and its resumption.
RESUMABLE_INFO_KEYS = frozenset({"created_by"})
