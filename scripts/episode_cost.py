"""What handing episodes to the closed loop costs the server: CPU per step and bytes per episode.

    .venv/bin/python scripts/episode_cost.py models/vlc-mw50 --steps 200 --repeats 3

Streams one episode of random frames of the checkpoint's size through a `StreamingScorer`,
one step per call as a lone actor's steps arrive, with and without `keep_episodes` (what
`vlc-server --publish-episodes` turns on), alternating, and prints the median milliseconds
per step of each, the extra, and the size and encoding time of the episode's EpisodeFeatures
message. Then the relabel's share (vlc-loop --relabel): the round's rescoring of the episode
from its features, the size of its entry in a Relabel message, and the actor's time to
rewrite its stored rewards (a real replay buffer). One torch thread, as the server runs
beside the actors.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch

from vlc_service import checkpoint
from vlc_service.episodes import encode_episode
from vlc_service.streaming import LoadedModel, StepInput, StreamingScorer


def stream(model: LoadedModel, frames: np.ndarray, keep: bool, name: str) -> tuple[float, StreamingScorer]:
    """Seconds per step of one episode streamed step by step."""
    scorer = StreamingScorer(model, keep_episodes=keep)
    started = time.perf_counter()
    for t, frame in enumerate(frames):
        scorer.process([StepInput("a0", name, t, "Close a door with a revolving joint", frame, last=t == len(frames) - 1,
                                  success=False)])  # fmt: skip
    return (time.perf_counter() - started) / len(frames), scorer


def relabel_cost(critic, episode, repeats: int) -> dict:
    """ms to rescore the episode from its features, its bytes in a Relabel, ms for the actor to apply it."""
    from types import SimpleNamespace

    from vlc_client.actor.relabelling import EpisodeSlots
    from vlc_client.actor.sac import ReplayBuffer
    from vlc_client.relabel import RelabelledScores, decode_relabel, encode_relabel
    from vlc_trainer.loop.rounds import model_scores

    kept = SimpleNamespace(episode=episode, record=SimpleNamespace(caption=episode.caption))
    rescore = []
    for _ in range(repeats):
        started = time.perf_counter()
        scores = model_scores(critic, [kept])[0]  # (T + 1,)
        rescore.append(time.perf_counter() - started)
    one = len(encode_relabel("vlc-x", [RelabelledScores(episode.episode_id, scores, episode.model_version)]))
    empty = len(encode_relabel("vlc-x", []))
    buffer = ReplayBuffer(39, 4, 20_000)
    slots = EpisodeSlots(buffer)
    for _ in range(len(scores) - 1):
        slots.add(episode.episode_id, buffer.add(np.zeros(39), np.zeros(4), 0.0, np.zeros(39), False), False)
    payload = encode_relabel("vlc-x", [RelabelledScores(episode.episode_id, scores, episode.model_version)])
    started = time.perf_counter()
    slots.apply(decode_relabel(payload), lambda s, ok: (s[1:] - s[0] + 50 * ok).astype(np.float32))
    apply_ms = 1e3 * (time.perf_counter() - started)
    return {"rescore_ms_per_episode": round(1e3 * statistics.median(rescore), 2),
            "relabel_bytes_per_episode": one - empty, "relabel_apply_ms_per_episode": round(apply_ms, 3)}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--steps", type=int, default=200, help="steps of the episode (vlc-bench rl: 200)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    critic, config = checkpoint.load(args.checkpoint)
    model = LoadedModel(critic, config.version, config)
    size = model.frame_size
    frames = np.random.default_rng(0).integers(0, 256, (args.steps, size, size, 3), dtype=np.uint8)
    model.warm_up()
    stream(model, frames[:20], True, "warm")
    plain, kept = [], []
    for r in range(args.repeats):
        plain.append(stream(model, frames, False, f"p{r}")[0])
        seconds, scorer = stream(model, frames, True, f"k{r}")
        kept.append(seconds)
    episode = scorer.finished[0]
    started = time.perf_counter()
    payload = encode_episode(episode)
    encode_ms = 1e3 * (time.perf_counter() - started)
    result = relabel_cost(critic, episode, args.repeats)
    result |= {"steps": args.steps, "ms_per_step_plain": round(1e3 * statistics.median(plain), 3),
              "ms_per_step_keeping": round(1e3 * statistics.median(kept), 3),
              "extra_ms_per_step": round(1e3 * (statistics.median(kept) - statistics.median(plain)), 3),
              "episode_bytes": len(payload), "bytes_per_step": round(len(payload) / args.steps),
              "encode_ms": round(encode_ms, 2), "repeats": args.repeats}  # fmt: skip
    print(json.dumps(result))


if __name__ == "__main__":
    main()
