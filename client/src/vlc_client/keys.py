"""The Zenoh key expressions of the bus: the one place that spells them.

Every key lives under `vlc/<ns>/`; see the key table in docs/design.md. Names that end up in a key
(namespace, actor id, server id) must be single, literal key chunks, so a peer can never
widen a subscription with `*`, `**` or `$*`, or climb out of its own subtree with `/`.
"""

from __future__ import annotations

import re

ROOT = "vlc"
DEFAULT_NAMESPACE = "default"
# Where a server listens and every other process connects when told nothing: loopback only.
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"

# A literal chunk: no '/', no wildcard or verbatim characters, nothing that Zenoh reserves.
_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]{1,128}$")


def check_name(value: str, what: str = "name") -> str:
    """Return `value` if it can be one literal key chunk; raise ValueError naming it otherwise."""
    if not isinstance(value, str) or not _CHUNK.fullmatch(value):
        raise ValueError(
            f"invalid {what} {value!r}: use 1-128 characters from letters, digits, '_', '-', '.' "
            "(no '/', '*', '$', '?', '#' or spaces)"
        )
    return value


def _ns(namespace: str) -> str:
    return f"{ROOT}/{check_name(namespace, 'namespace')}"


def obs(namespace: str, actor_id: str) -> str:
    """Observations of one actor, actor -> server."""
    return f"{_ns(namespace)}/obs/{check_name(actor_id, 'actor id')}"


def obs_all(namespace: str) -> str:
    """What a server subscribes to: the observations of every actor."""
    return f"{_ns(namespace)}/obs/*"


def obs_matching(namespace: str, actors: str) -> str:
    """The observations of the actors whose ids match one key chunk: `*` (all) or a pattern
    with Zenoh's in-chunk wildcard, e.g. `reach-v3-$*` (what vlc-record subscribes to)."""
    if not re.fullmatch(r"(\*|([A-Za-z0-9_.\-]|\$\*){1,128})", actors or ""):
        raise ValueError(
            f"invalid actors pattern {actors!r}: one key chunk, * or letters, digits, '_', '-', '.' and $*"
        )
    return f"{_ns(namespace)}/obs/{actors}"


def reward(namespace: str, actor_id: str) -> str:
    """Rewards for one actor, server -> actor."""
    return f"{_ns(namespace)}/reward/{check_name(actor_id, 'actor id')}"


def error(namespace: str, actor_id: str) -> str:
    """Errors for one actor, server -> actor, in place of a Reward."""
    return f"{_ns(namespace)}/error/{check_name(actor_id, 'actor id')}"


def answers(namespace: str, actor_id: str) -> str:
    """Rewards and Errors of one actor with one subscription: `vlc/<ns>/*/<actor_id>`.

    Zenoh keeps samples in order within one subscription, not across two: subscribed
    separately, a Reward can be handed over after the Errors that followed it. This also
    matches the actor's own obs key, so subscribe with `allowed_origin=Locality.REMOTE`
    and sort samples with `kind_of`.
    """
    return f"{_ns(namespace)}/*/{check_name(actor_id, 'actor id')}"


def kind_of(key: str) -> str:
    """ "obs", "reward" or "error": the kind of a per-actor key."""
    parts = str(key).split("/")
    if len(parts) != 4 or parts[0] != ROOT:
        raise ValueError(f"not a per-actor VLC key: {key!r}")
    return parts[2]


def score(namespace: str) -> str:
    """Queryable: a whole video in (ScoreRequest), per-step scores out (ScoreReply)."""
    return f"{_ns(namespace)}/score"


def status(namespace: str) -> str:
    """Queryable: the server's Status."""
    return f"{_ns(namespace)}/status"


def alive_server(namespace: str, server_id: str) -> str:
    """Liveliness token of one running server."""
    return f"{_ns(namespace)}/alive/server/{check_name(server_id, 'server id')}"


def alive_servers(namespace: str) -> str:
    """Liveliness query/subscription over every server of a namespace."""
    return f"{_ns(namespace)}/alive/server/*"


def model_announce(namespace: str) -> str:
    """Pub/sub: CheckpointAnnounce, trainer -> servers."""
    return f"{_ns(namespace)}/model/announce"


def model_latest(namespace: str) -> str:
    """Queryable: the latest CheckpointAnnounce, for servers that join late."""
    return f"{_ns(namespace)}/model/latest"


def model_chunk(namespace: str) -> str:
    """Queryable: ChunkRequest -> Chunk, the bytes of an announced checkpoint."""
    return f"{_ns(namespace)}/model/chunk"


def loop_episode(namespace: str, actor_id: str) -> str:
    """Pub/sub: EpisodeFeatures, server -> online trainer (vlc-server --publish-episodes).

    One chunk deeper than the per-actor keys, so an actor's `answers` subscription
    (`vlc/<ns>/*/<actor>`) never matches it."""
    return f"{_ns(namespace)}/loop/episode/{check_name(actor_id, 'actor id')}"


def loop_episodes(namespace: str) -> str:
    """What an online trainer subscribes to: every actor's finished episodes."""
    return f"{_ns(namespace)}/loop/episode/*"


def loop_relabel(namespace: str, actor_id: str) -> str:
    """Pub/sub: Relabel, online trainer -> one actor (vlc-loop --relabel): new scores of its
    finished episodes after a checkpoint is published. One chunk deeper than the per-actor keys,
    like loop_episode."""
    return f"{_ns(namespace)}/loop/relabel/{check_name(actor_id, 'actor id')}"


def actor_of(key: str) -> str:
    """The actor id at the end of an obs/reward/error key (what a server reads off a sample)."""
    parts = str(key).split("/")
    if len(parts) != 4 or parts[0] != ROOT or parts[2] not in {"obs", "reward", "error"}:
        raise ValueError(f"not a per-actor VLC key: {key!r}")
    return check_name(parts[3], "actor id")
