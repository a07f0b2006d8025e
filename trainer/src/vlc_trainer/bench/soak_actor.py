"""One soak actor (a process of `vlc-bench soak`): raw observations out, every raw answer logged.

It publishes like RewardClient (BLOCK congestion control, answers on one subscription) but
keeps every answer it receives, so the bench can count what a client library would hide:
answers lost, duplicated, or out of step order. Up to `--in-flight` steps await their answer
at once; an episode ends with `last` and the next one starts at step 0.

    python -m vlc_trainer.bench.soak_actor --endpoint tcp/127.0.0.1:7447 --actor-id a0 --out a0.json
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import threading
import time

import numpy as np
import zenoh

from vlc_client import entrypoint, keys, server_process
from vlc_client.bus import BusConfig, open_session
from vlc_client.proto import Error, Reward
from vlc_client.render_spec import DEFAULT_SIZE
from vlc_client.reward_client import observation

CAPTION = "open the drawer"


def run(endpoint: str, namespace: str, actor_id: str, steps: int, episode_steps: int, size: int, in_flight: int,
        timeout_s: float) -> dict:  # fmt: skip
    """Publish `steps` observations; returns what was sent and every answer (with receive times)."""
    session = open_session(BusConfig(connect=(endpoint,)))
    answers: list[tuple[str, str, int, float]] = []  # (kind, episode, step, received at)
    arrived = threading.Condition()

    def on_answer(sample: zenoh.Sample) -> None:  # Zenoh's thread: parse and append, nothing more
        kind = keys.kind_of(str(sample.key_expr))
        message = (Reward if kind == "reward" else Error).FromString(sample.payload.to_bytes())
        with arrived:
            answers.append((kind, message.episode_id, message.step, time.monotonic()))
            arrived.notify_all()

    subscriber = session.declare_subscriber(keys.answers(namespace, actor_id), on_answer,
                                            allowed_origin=zenoh.Locality.REMOTE)  # fmt: skip
    publisher = session.declare_publisher(
        keys.obs(namespace, actor_id), congestion_control=zenoh.CongestionControl.BLOCK
    )
    server_process.wait_for_server(session, namespace, timeout=60)
    while not publisher.matching_status.matching:
        time.sleep(0.005)
    frames = np.random.default_rng(abs(hash(actor_id)) % 2**32).integers(0, 256, (episode_steps, size, size, 3),
                                                                       dtype=np.uint8)  # fmt: skip
    sent: list[tuple[str, int, float]] = []  # (episode, step, sent at)
    for i in range(steps):
        with arrived:  # at most `in_flight` unanswered
            if not arrived.wait_for(lambda i=i: i - len(answers) < in_flight, timeout=timeout_s):
                break  # an answer is lost: stop here, the bench counts it
        episode, t = f"e{i // episode_steps}", i % episode_steps
        publisher.put(observation(actor_id, episode, t, frames[t], CAPTION, last=t == episode_steps - 1)
                      .SerializeToString())  # fmt: skip
        sent.append((episode, t, time.monotonic()))
    with arrived:
        arrived.wait_for(lambda: len(answers) >= len(sent), timeout=timeout_s)
    time.sleep(0.5)  # a duplicate would come now
    subscriber.undeclare()
    publisher.undeclare()
    session.close()
    return {"actor_id": actor_id, "sent": sent, "answers": answers}


@dataclasses.dataclass(frozen=True)
class Args:
    endpoint: str
    """The server's endpoint (a peer listening on it)."""
    actor_id: str
    """This actor's id on the bus."""
    out: pathlib.Path
    """Where the JSON of what was sent and received goes."""
    namespace: str = "soak"
    steps: int = 1000
    """Observations to publish."""
    episode_steps: int = 100
    """Steps per episode (the last one is sent with last=true)."""
    size: int = DEFAULT_SIZE
    """Frame size, the model's."""
    in_flight: int = 4
    """Steps that may await their answer at once."""
    timeout_s: float = 30.0
    """Give up waiting for an answer after this long (it is counted lost)."""


def main(args: Args) -> None:
    result = run(args.endpoint, args.namespace, args.actor_id, args.steps, args.episode_steps, args.size,
                 args.in_flight, args.timeout_s)  # fmt: skip
    args.out.write_text(json.dumps(result))


if __name__ == "__main__":
    entrypoint.run("soak-actor", Args, main, __doc__)
