"""After a published round: each actor's stored episodes rescored by the new critic (`vlc-loop --relabel`).

The round has just scored every ring episode under its weights (for its own log), so the
relabel costs no extra pass: the scores are grouped by actor and sent as one `Relabel` message
per actor on vlc/<ns>/loop/relabel/<actor>; the actor rewrites the critic part of those
episodes' stored rewards (`vlc_client.actor.relabelling`). Episodes no longer in the ring keep
the rewards they were given.
"""

from __future__ import annotations

import collections

import numpy as np
import zenoh

from vlc_client import keys
from vlc_client.relabel import RelabelledScores, encode_relabel
from vlc_trainer.loop.ring import OnPolicyEpisode


def relabel_payloads(episodes: list[OnPolicyEpisode], scores: list[np.ndarray], version: str) -> dict[str, bytes]:
    """actor id -> the Relabel message of its episodes among `episodes` (scores[i]: episodes[i]'s, (T + 1,))."""
    by_actor: dict[str, list[RelabelledScores]] = collections.defaultdict(list)
    for e, s in zip(episodes, scores, strict=True):
        by_actor[e.episode.actor_id].append(RelabelledScores(e.episode.episode_id, s, e.episode.model_version))
    return {actor: encode_relabel(version, relabelled) for actor, relabelled in by_actor.items()}


def send_relabels(session: zenoh.Session, namespace: str, payloads: dict[str, bytes]) -> int:
    """Publish each actor's relabel; returns the bytes sent."""
    for actor, payload in payloads.items():
        session.put(keys.loop_relabel(namespace, actor), payload)
    return sum(map(len, payloads.values()))
