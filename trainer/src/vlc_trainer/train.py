"""The training loop of `vlc-train` (its options, and what --help prints: train_cli.py)."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
import zlib
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
import tqdm
from torch import nn

from vlc_client.render_spec import RenderSpec
from vlc_client.tasks import resolve_tasks
from vlc_service.devices import torch_device
from vlc_service.model import Critic
from vlc_service.model.scoring import clip_features, final_scores
from vlc_trainer import entrypoint, train_cli
from vlc_trainer.clips import BatchSampler, FrameStore, even_indices, pixel_augmentation
from vlc_trainer.data import Dataset, DatasetError, EpisodeRecord
from vlc_trainer.features import FeatureStore, build_caches
from vlc_trainer.lerobot.importer import POLICY as LEROBOT_POLICY
from vlc_trainer.lerobot.importer import open_dataset
from vlc_trainer.losses import vlc_loss
from vlc_trainer.publishing import TrainingPublisher
from vlc_trainer.rerun_scalars import RerunScalars
from vlc_trainer.run_dir import Saver, resume
from vlc_trainer.train_cli import Args  # the options live torch-free, for --help


class PairScorer(nn.Module):
    """forward = every caption against every clip, so DDP can wrap the whole training step."""

    def __init__(self, critic: Critic) -> None:
        super().__init__()
        self.critic = critic

    def forward(self, videos: torch.Tensor, captions: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        feats = clip_features(self.critic, videos)  # (V, T, W)
        text = self.critic.encode_text(captions)  # (C, D): caption codes
        return self.critic.pairwise_scores(text, feats), self.critic.clamped_logit_scale()  # (C, V, T), ()


# What starts pretrained (tuned MiniLM layers, tuned tower blocks) is "lightly tuned" at this
# share of --lr: at the full rate the tower's top forgot ImageNet within 200 steps (validation
# R@1 fell to 3%).
PRETRAINED_LR_SCALE = 0.1


def param_groups(critic: Critic) -> list[dict[str, Any]]:
    """Everything at --lr, except what starts pretrained: at PRETRAINED_LR_SCALE of it."""
    text = list(critic.text_top.parameters()) if critic.text_top is not None else []
    tower = critic.tower.tuned_parameters() if critic.tower is not None else []
    pretrained = {id(p) for p in text + tower}
    groups = [{"params": [p for p in critic.parameters() if id(p) not in pretrained], "lr_scale": 1.0}]
    if pretrained:
        groups.append({"params": text + tower, "lr_scale": PRETRAINED_LR_SCALE})
    return groups


def optimizer_for(critic: Critic, lr: float, weight_decay: float) -> torch.optim.AdamW:
    """AdamW over `param_groups`, each group at `lr` times its scale: vlc-train's, vlc-loop's and
    the training bench's optimizer."""
    optimizer = torch.optim.AdamW(param_groups(critic), lr=lr, weight_decay=weight_decay)
    scale_lr(optimizer, lr)
    return optimizer


def scale_lr(optimizer: torch.optim.Optimizer, lr: float, schedule: float = 1.0) -> None:
    """Each group's learning rate: `lr` times its group's scale times the schedule's factor."""
    for group in optimizer.param_groups:
        group["lr"] = lr * group["lr_scale"] * schedule


def is_noisy(policy: str) -> bool:
    """The failures --negatives noisy keeps: the noisy expert's, and a LeRobot dataset's (policy unknown)."""
    return policy.startswith("noisy") or policy == LEROBOT_POLICY


def is_val(record: EpisodeRecord, fraction: float) -> bool:
    return zlib.crc32(record.id.encode()) % 1000 < fraction * 1000


def load_records(args: Args) -> tuple[RenderSpec, list[tuple[Dataset, EpisodeRecord]]]:
    """The datasets' shared render spec and their episodes of --tasks (the datasets must share it)."""
    tasks = None if args.tasks == "all" else set(resolve_tasks(args.tasks))
    renders, records = [], []
    for root in args.data:
        data = open_dataset(root, progress=args.progress)  # a LeRobot dataset is imported once
        renders.append(data.render)
        cut = [r for r in data if r.cut]
        if cut:  # recorded episodes that stopped before their end: outcome unknown
            print(f"vlc-train: left out {len(cut)} cut-off episode(s) of {root}", file=sys.stderr)
        records += [(data, r) for r in data if (tasks is None or r.task in tasks) and not r.cut]
    if len(set(renders)) > 1:
        raise DatasetError(f"the datasets were rendered differently: {sorted(set(map(str, renders)))}")
    render = renders[0]
    if render.width != render.height:
        raise DatasetError(f"the critic takes square frames; the data has {render.width}x{render.height}")
    if not records:
        raise DatasetError(f"no episodes of the tasks {args.tasks!r} in {[str(p) for p in args.data]}")
    return render, records


@torch.no_grad()
def validate(
    critic: Critic, store: FrameStore | FeatureStore, records: list[EpisodeRecord], captions: list[str]
) -> dict[str, float]:
    """Video->text cross-entropy and R@1 of held-out successes over all training captions."""
    successes = [r for r in records if r.success]
    if not successes:
        return {"val_video_to_text": float("nan"), "val_r1": float("nan")}

    def features(chunk: list[EpisodeRecord]) -> torch.Tensor:
        F = critic.config.max_frames
        videos = np.stack([store.clip(r, even_indices(r.n_frames, F)) for r in chunk])  # (n, F, H, W, 3) or (n, F, ...)
        return clip_features(critic, torch.from_numpy(videos))  # (n, F, W)

    critic.eval()
    text = critic.encode_text(captions)  # (K, D): caption codes
    targets = torch.tensor([captions.index(r.caption) for r in successes], device=critic.device)  # (N,)
    logits = final_scores(critic, text, successes, features) * critic.clamped_logit_scale()  # (N, K)
    critic.train()
    return {
        "val_video_to_text": nn.functional.cross_entropy(logits, targets).item(),
        "val_r1": (logits.argmax(1) == targets).float().mean().item(),
    }


def stores(critic: Critic, pairs, args: Args, rank: int, world: int, size: int):
    """Frames (`size` px square, and pixel augmentation), or cached tower features (not augmented)."""
    if not args.model.pretrained_tower:
        return FrameStore(pairs), pixel_augmentation(size) if args.augment else None
    if rank == 0:  # one process computes what is missing; the others wait and read
        build_caches(critic, pairs, args.progress)
    if world > 1:
        dist.barrier()
    caches = build_caches(critic, pairs, progress=False)  # complete now: only opens them
    return FeatureStore(pairs, caches), None


def lr_at(step: int, args: Args) -> float:
    if step < args.warmup:
        return (step + 1) / args.warmup
    progress = (step - args.warmup) / max(1, args.steps - args.warmup)
    return 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))


def main(args: Args) -> dict[str, Any]:
    rank, world, device = start(args)
    rng = np.random.default_rng([args.seed, rank])
    render, pairs = load_records(args)
    records = [r for _, r in pairs]
    captions = sorted({r.caption for r in records})
    critic = Critic(args.model).to(device).train()
    store, augment = stores(critic, pairs, args, rank, world, size=render.width)
    scorer = PairScorer(critic)
    step_model = nn.parallel.DistributedDataParallel(scorer) if world > 1 else scorer
    optimizer = optimizer_for(critic, args.lr, args.weight_decay)
    start_step, best = resume(args.out / "last", critic, optimizer, rng, device) if args.resume else (0, math.inf)
    sampler = batch_sampler(args, pairs, store, augment, rng)
    logger = RerunScalars(args.rerun, "vlc-train", "step") if args.rerun and rank == 0 else None
    publisher = TrainingPublisher(args.publishing) if args.publishing.publish and rank == 0 else None
    extra = {"render": render, "tasks": sorted({r.task for r in records}), "captions": captions}
    saver = Saver(args.out, critic, optimizer, rng, best, extra, _jsonable(args), publisher)
    val = [r for r in records if is_val(r, args.val_fraction)]

    end = min(args.steps, args.stop_at) if args.stop_at else args.steps
    bar = tqdm.tqdm(range(start_step, end), initial=start_step, total=args.steps, unit="step",
                    disable=not args.progress or rank != 0, file=sys.stderr)  # fmt: skip
    clips, begin = 0, time.perf_counter()
    for step in bar:
        batch = sampler.sample()
        losses = train_step(step_model, optimizer, batch, step, args, device)
        clips += len(batch.ids) * world
        bar.set_postfix(loss=f"{losses['loss'].item():.3f}")
        if logger:
            logger.log(
                step, {k: v.item() for k, v in losses.items()} | {"lr": optimizer.param_groups[0]["lr"]}, train_entity
            )
        if (step + 1) % args.eval_every == 0 or step + 1 == end:
            if rank == 0:
                metrics = validate(critic, store, val, captions)
                saver.save(step + 1, losses, metrics)
                if logger:
                    logger.log(step, metrics, train_entity)
            if world > 1:
                dist.barrier()
    bar.close()
    if logger:
        logger.close()
    wall = time.perf_counter() - begin
    summary = {"steps": args.steps, "resumed_from": start_step, "clips_per_s": round(clips / wall, 1) if wall else None,
               "wall_s": round(wall, 1), "history": saver.history, "best": str(saver.best_dir)}  # fmt: skip
    return finish(args, summary, publisher, rank, world)


def start(args: Args) -> tuple[int, int, torch.device]:
    """This process's rank, the world size and its device (one process a GPU under torchrun); seeds torch."""
    rank, world = int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1))
    if world > 1:
        dist.init_process_group("nccl" if args.device.startswith("cuda") else "gloo")
    device = torch_device(
        f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}" if world > 1 and args.device == "cuda" else args.device
    )
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    return rank, world, device


def batch_sampler(args: Args, pairs, store, augment, rng: np.random.Generator) -> BatchSampler:
    """Batches of the training split: every success a positive, extra negatives as --negatives chooses."""
    train = [r for _, r in pairs if not is_val(r, args.val_fraction)]
    positives = [r for r in train if r.success]
    negatives = [] if args.negatives == "none" else [
        r for r in train if not r.success and (args.negatives == "all" or is_noisy(r.policy))
    ]  # fmt: skip
    return BatchSampler(positives, negatives, store, args.captions_per_batch, args.failures_per_batch, rng, augment,
                        frames=args.model.max_frames)  # fmt: skip


def train_step(step_model, optimizer, batch, step: int, args: Args, device) -> dict[str, torch.Tensor]:
    """One optimizer step at this step's learning rate; the losses (scalars)."""
    scale_lr(optimizer, args.lr, lr_at(step, args))
    pair_scores, scale = step_model(torch.from_numpy(batch.videos).to(device), batch.captions)  # (C, V, T), ()
    losses = vlc_loss(pair_scores, scale, args.alpha)
    optimizer.zero_grad(set_to_none=True)
    losses["loss"].backward()
    optimizer.step()
    return losses


def finish(args: Args, summary: dict[str, Any], publisher, rank: int, world: int) -> dict[str, Any]:
    """Hold and close the publisher, write OUT/train.json (rank 0), leave the process group."""
    if publisher:
        summary["published"] = publisher.published
        publisher.hold()
        publisher.close()
    if rank == 0:
        brief = {k: v for k, v in summary.items() if k != "history"}
        if summary["history"]:  # a rerun of a finished run trains nothing: keep the record of the real one
            (args.out / "train.json").write_text(json.dumps(brief, indent=2) + "\n")
        print(json.dumps(brief))
    if world > 1:
        dist.destroy_process_group()
    return summary


def train_entity(name: str) -> str:
    """A training curve's place in the Rerun view: validation figures apart from the losses."""
    return f"train/{'val' if name.startswith('val_') else 'losses'}/{name}"


def _jsonable(args: Args) -> dict[str, Any]:
    return json.loads(json.dumps(dataclasses.asdict(args), default=str))


if __name__ == "__main__":
    # `python -m vlc_trainer.train` (torchrun): this module's own main, not a second copy of it
    entrypoint.run("vlc-train", Args, main, train_cli.__doc__)
