"""`vlc-loop`'s process: collect the episodes, run a round when due, gate, publish (options: loop_cli.py)."""

from __future__ import annotations

import collections
import json
import os
import shutil
import signal
import socket
import sys
import threading
import time
from typing import Any

import numpy as np
import torch

from vlc_client.bus import DEFAULT_ENDPOINT, open_session
from vlc_service import checkpoint
from vlc_service.model.feature_spec import feature_spec
from vlc_trainer import train_cli
from vlc_trainer.data import DatasetError
from vlc_trainer.loop.archive import EpisodeArchive
from vlc_trainer.loop.caption_tuning import trained_caption_parameters, with_tuned_captions
from vlc_trainer.loop.relabels import relabel_payloads, send_relabels
from vlc_trainer.loop.ring import EpisodeCollector, EpisodeRing
from vlc_trainer.loop.rounds import RoundTrainer
from vlc_trainer.loop_cli import Args
from vlc_trainer.rerun_scalars import RerunScalars
from vlc_trainer.train import batch_sampler, is_val, load_records, optimizer_for, stores


def offline_part(args: Args, critic, config: checkpoint.CheckpointConfig, rng: np.random.Generator):
    """The offline data as vlc-train reads it: sampler (training split), store, validation records, captions."""
    train_args = train_cli.Args(data=args.data, out=args.out, tasks=args.tasks, model=critic.config, seed=args.seed,
                                progress=args.progress, **args.batch_recipe())  # fmt: skip
    render, pairs = load_records(train_args)
    if render != config.render:
        raise DatasetError(
            f"{args.data[0]} was rendered as {render}, but {args.checkpoint} serves frames rendered as "
            f"{config.render}: their features would not match the episodes' (use the checkpoint's own data)"
        )
    store, augment = stores(critic, pairs, train_args, 0, 1, size=render.width)
    sampler = batch_sampler(train_args, pairs, store, augment, rng)
    records = [r for _, r in pairs]
    val = [r for r in records if is_val(r, args.val_fraction)]
    return train_args, sampler, store, val, sorted({r.caption for r in records})


def round_trainer(args: Args, command: str = "the loop") -> tuple[RoundTrainer, checkpoint.CheckpointConfig]:
    """The checkpoint's critic in a RoundTrainer on the offline data (its AdamW, its gate), and its config."""
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    critic, config = checkpoint.load(args.checkpoint)
    if critic.tower is None:
        raise DatasetError(f"{args.checkpoint} has no frozen image tower: {command} trains on its cached features")
    if args.tune != "all":  # each caption's own tensors, nothing else trained
        critic = with_tuned_captions(critic, config.captions, "deep" if args.tune == "captions-deep" else None)
        trained = trained_caption_parameters(critic, args.tune)
        optimizer = torch.optim.AdamW(trained, lr=args.caption_lr, weight_decay=0.0)
    else:
        optimizer = optimizer_for(critic, args.lr, args.weight_decay)
    _, sampler, store, val, captions = offline_part(args, critic, config, rng)
    trainer = RoundTrainer(critic.train(), optimizer, sampler, store, sampler.by_caption, val, captions, args, rng)
    return trainer, config


class RoundLog:
    """OUT/rounds.jsonl, and the Rerun view when asked; vlc-harden's rounds write theirs the same way."""

    def __init__(self, out, rerun: str | None, command: str = "vlc-loop") -> None:
        out.mkdir(parents=True, exist_ok=True)
        self.path, self.command = out / "rounds.jsonl", command
        self.rr = RerunScalars(rerun, command, "round") if rerun else None

    def write(self, entry: dict[str, Any]) -> None:
        with open(self.path, "a") as f:
            f.write(json.dumps(entry) + "\n")
        print(f"{self.command}: " + json.dumps({k: v for k, v in entry.items() if not isinstance(v, dict)}), flush=True)
        self.to_rerun(entry)

    def to_rerun(self, entry: dict[str, Any]) -> None:
        if self.rr is not None:
            self.rr.log(entry["round"], entry, lambda name: f"{self.command.removeprefix('vlc-')}/{name}")

    def close(self) -> None:
        if self.rr is not None:
            self.rr.close()


def publish_round(trainer: RoundTrainer, config: checkpoint.CheckpointConfig, args: Args, ring: EpisodeRing, round_: int,
                  publisher) -> str:  # fmt: skip
    """Save the round's weights as a checkpoint (the last --keep-published kept) and announce them."""
    root = args.out / "published"
    directory = root / f"round-{round_:04d}"
    captions = sorted(set(config.captions) | set(ring.by_caption))
    extra = {"render": config.render, "tasks": list(config.tasks), "captions": captions,
             "loop": {"round": round_, "from": config.version}}  # fmt: skip
    version = checkpoint.save(directory, trainer.critic, extra=extra)
    if publisher is not None:
        publisher.publish(directory)
    for old in sorted(root.glob("round-*"))[: -args.keep_published]:
        shutil.rmtree(old, ignore_errors=True)
    return version


def main(args: Args) -> dict[str, Any]:
    trainer, config = round_trainer(args)
    critic = trainer.critic
    session = open_session(args.bus.or_default(connect=(DEFAULT_ENDPOINT,)))
    ring = EpisodeRing(args.ring, feature_spec(critic, config.render))
    collector = EpisodeCollector(session, args.namespace, ring)
    archive = None
    if args.save_episodes:  # the ring on disk, as a dataset vlc-train reads
        archive = EpisodeArchive(args.out / "episodes", config.render, ring.spec, args.ring)
    publisher = None
    if args.publish:
        from vlc_service.checkpoint_bus import CheckpointPublisher

        publisher = CheckpointPublisher(
            session, args.namespace, source=f"vlc-loop@{socket.gethostname()}:{os.getpid()}"
        )
    log = RoundLog(args.out, args.rerun)
    log.write({"round": 0, "version": config.version, "val_r1": trainer.reference["val_r1"],
               "val_video_to_text": trainer.reference["val_video_to_text"], "time": time.time()})  # fmt: skip
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():  # Ctrl-C and SIGTERM end the loop between rounds
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    rounds, since, began = [], 0, time.monotonic()
    last_round = began
    try:
        while not stop.is_set():
            for kept in collector.drain():
                if archive is not None:
                    archive.add(kept)
            new = ring.received - since
            waited = time.monotonic() - last_round
            if new >= args.episodes_per_round or (new >= args.min_episodes and waited >= 60 * args.round_minutes):
                fresh, kept = ring.since(since), ring.episodes()
                entry, scores = trainer.run(kept, fresh)
                entry = {"round": len(rounds) + 1, **entry}
                since, last_round = ring.received, time.monotonic()
                entry["served_by"] = dict(collections.Counter(e.episode.model_version for e in fresh))
                entry["version"] = publish_round(trainer, config, args, ring, entry["round"], publisher) if (
                    entry["gate_passed"]) else None  # fmt: skip
                if entry["version"] and args.relabel and publisher is not None:
                    payloads = relabel_payloads(kept, scores, entry["version"])
                    entry["relabelled_episodes"] = len(kept)
                    entry["relabel_bytes"] = send_relabels(session, args.namespace, payloads)
                entry |= {"bus_bytes_per_episode": round(collector.bytes_received / max(1, ring.received)),
                          "ring_bytes": ring.nbytes, "dropped": collector.dropped, "refused": dict(ring.refused),
                          "time": time.time()}  # fmt: skip
                log.write(entry)
                rounds.append(entry)
                if args.max_rounds and len(rounds) >= args.max_rounds:
                    break
            if args.max_minutes and time.monotonic() - began >= 60 * args.max_minutes:
                break
            stop.wait(0.2)
    finally:
        collector.close()
        if publisher is not None:
            if any(r["version"] for r in rounds) and not stop.is_set():
                stop.wait(args.publish_hold_s)  # a server may still be fetching the last one
            publisher.close()
        session.close()
        log.close()
    summary = {"rounds": len(rounds), "published": [r["version"] for r in rounds if r["version"]],
               "episodes": ring.received, "out": str(args.out)}  # fmt: skip
    print(json.dumps(summary), file=sys.stderr)
    return summary
