"""Fuzzing the server's input (hypothesis): every observation and score payload, however wrong,
gets one Error or one answer, the server never dies, and a neighbouring stream is unaffected.

Two levels: the server's own decode-and-score path in process (thousands of cases a second,
the same functions `CriticServer` calls per arrival), and a real server on loopback that gets
the payloads published raw while a neighbour actor streams beside them. `make test` runs a
few hundred cases; the `slow` run more than 10,000.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vlc_client import codec
from vlc_client.proto import Error, ErrorCode, Image, Observation, Reward, ScoreRequest
from vlc_service.server import queries
from vlc_service.server.wire import decode_observation, peek_identity
from vlc_service.settings import WireLimits
from vlc_service.streaming import Limits, Rejected, Scored, StepInput, StreamingScorer

SIZE = 32  # the tiny model's frames
U32, U64 = 2**32 - 1, 2**64 - 1
CODES = set(ErrorCode.values()) - {ErrorCode.ERROR_CODE_UNSPECIFIED}
QUICK = settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
LONG = settings(max_examples=5000, deadline=None, suppress_health_check=list(HealthCheck))


# -- what a wrong payload can look like --------------------------------------------------------


def images() -> st.SearchStrategy[Image]:
    """Mostly wrong images: extreme sizes, steps and encodings, data too short or too long; some right."""
    good = st.builds(lambda seed: codec.encode_rgb8(np.random.default_rng(seed).integers(0, 256, (SIZE, SIZE, 3),
                     dtype=np.uint8)), st.integers(0, 2**16))  # fmt: skip
    wrong = st.builds(
        Image,
        height=st.one_of(st.sampled_from([0, 1, SIZE, 2**16, U32]), st.integers(0, U32)),
        width=st.one_of(st.sampled_from([0, 1, SIZE, 2**16, U32]), st.integers(0, U32)),
        encoding=st.one_of(st.sampled_from(["rgb8", "jpeg", "png", "bgr8", ""]), st.text(max_size=20)),
        step=st.one_of(st.sampled_from([0, 1, SIZE * 3, U32]), st.integers(0, U32)),
        data=st.one_of(st.binary(max_size=64), st.just(bytes(SIZE * SIZE * 3)), st.just(bytes(SIZE * SIZE * 3 - 1))),
    )
    return st.one_of(good, wrong)


def observations() -> st.SearchStrategy[Observation]:
    def build(actor_id, episode_id, step, caption, image, stamp_ns, last, success):
        obs = Observation(actor_id=actor_id, episode_id=episode_id, step=step, caption=caption, stamp_ns=stamp_ns,
                          last=last)  # fmt: skip
        if image is not None:
            obs.image.CopyFrom(image)
        if success is not None:
            obs.success = success
        return obs

    return st.builds(
        build,
        actor_id=st.sampled_from(["", "fuzz", "someone-else"]),
        episode_id=st.one_of(st.sampled_from(["", "e0", "e1"]), st.text(max_size=40)),
        step=st.one_of(st.sampled_from([0, 1, 2, U32]), st.integers(0, U32)),
        caption=st.one_of(st.sampled_from(["", "open the drawer"]), st.text(max_size=50), st.just("x" * 5000)),
        image=st.one_of(st.none(), images()),
        stamp_ns=st.integers(0, U64),
        last=st.booleans(),
        success=st.one_of(st.none(), st.booleans()),
    )


def plausible() -> st.SearchStrategy[Observation]:
    """Well-formed observations of a few episodes at early steps: rewards, and the step-order errors."""
    frame = np.zeros((SIZE, SIZE, 3), np.uint8)
    return st.builds(
        lambda episode, step, last: Observation(actor_id="fuzz", episode_id=episode, step=step, caption="open the drawer",
                                                image=codec.encode_rgb8(frame), last=last),
        st.sampled_from([f"p{i}" for i in range(8)]), st.integers(0, 3), st.booleans(),
    )  # fmt: skip


def payloads() -> st.SearchStrategy[bytes]:
    """Random bytes, whole observations (some plausible), and observations cut short or with bytes appended."""
    whole = st.one_of(observations(), plausible()).map(lambda o: o.SerializeToString())
    cut = st.tuples(whole, st.floats(0, 1)).map(lambda p: p[0][: int(len(p[0]) * p[1])])
    padded = st.tuples(whole, st.binary(min_size=1, max_size=16)).map(lambda p: p[0] + p[1])
    return st.one_of(st.binary(max_size=256), whole, cut, padded)


def score_requests() -> st.SearchStrategy[bytes]:
    frames = st.lists(images(), max_size=6)
    whole = st.builds(lambda c, f: ScoreRequest(caption=c, frames=f).SerializeToString(),
                      st.one_of(st.just(""), st.text(max_size=30)), frames)  # fmt: skip
    return st.one_of(st.binary(max_size=256), whole, whole.map(lambda b: b[: len(b) // 2]))


# -- the server's path, in process ---------------------------------------------------------------


class Pipeline:
    """What CriticServer does with one arrival (wire check, then the scorer), beside a neighbour
    stream whose rewards must come out as if the fuzz were not there."""

    def __init__(self, model, neighbour_frames):
        # Room for every fuzzed episode that opens (they never end), so the neighbour's always fit.
        self.scorer = StreamingScorer(model, Limits(max_episodes=100_000, max_caption_chars=1000))
        self.neighbour = neighbour_frames
        self.expected = model.score_video(neighbour_frames, "open the drawer")  # (T,)
        self.t = 0

    def arrival(self, payload: bytes) -> None:
        who, decoded = decode_observation("fuzz", payload)
        assert who.actor_id == "fuzz"
        if isinstance(decoded, Rejected):
            outcome = decoded
        else:
            assert isinstance(decoded, StepInput)
            (outcome,) = self.scorer.process([decoded])
        assert isinstance(outcome, Scored | Rejected)
        if isinstance(outcome, Rejected):
            assert outcome.code in CODES and outcome.message
        else:
            assert np.isfinite(outcome.score) and np.isfinite(outcome.reward)
        self.neighbour_step()

    def neighbour_step(self) -> None:
        t = self.t % len(self.neighbour)
        item = StepInput("neighbour", f"n{self.t // len(self.neighbour)}", t, "open the drawer", self.neighbour[t],
                         last=t == len(self.neighbour) - 1)  # fmt: skip
        (outcome,) = self.scorer.process([item])
        assert isinstance(outcome, Scored), outcome
        assert outcome.score == pytest.approx(float(self.expected[t]), abs=1e-5)
        self.t += 1


@pytest.fixture
def pipeline(kit):
    return Pipeline(kit.tiny_model(), kit.frames(5, seed=3))  # one per test, shared by its examples


def check_observations(pipeline, payload):
    pipeline.arrival(payload)
    peek_identity("fuzz", payload[:4096])  # the oversize path's peek never raises either


def check_score_request(pipeline, payload):
    reply = queries.score(payload, pipeline.scorer.model, max_frames=4)
    if reply.HasField("error"):
        assert reply.error.code in CODES and reply.error.message and not reply.scores
    else:
        assert len(reply.scores) == len(reply.rewards) >= 1 and reply.rewards[0] == 0.0


@QUICK
@given(payload=payloads())
def test_every_observation_payload_gets_an_outcome_and_the_neighbour_is_untouched(pipeline, payload):
    check_observations(pipeline, payload)


@QUICK
@given(payload=score_requests())
def test_every_score_request_gets_scores_or_an_error(pipeline, payload):
    check_score_request(pipeline, payload)


@pytest.mark.slow
@LONG
@given(payload=payloads())
def test_many_observation_payloads(pipeline, payload):
    check_observations(pipeline, payload)


@pytest.mark.slow
@LONG
@given(payload=score_requests())
def test_many_score_requests(pipeline, payload):
    check_score_request(pipeline, payload)


# -- a real server on loopback -------------------------------------------------------------------


def fuzz_the_server(sessions, serve, kit, cases: list[bytes]) -> None:
    """Publish `cases` raw as one actor while a neighbour streams; one answer each, and the neighbour's rewards."""
    model = kit.tiny_model()
    server = serve(model, wire=WireLimits(max_payload_bytes=1 << 16), limits=Limits(max_episodes=100_000))
    fuzz, neighbour = kit.Actor(sessions[1], "fuzz"), kit.Actor(sessions[1], "neighbour")
    video = kit.frames(4, seed=5)
    seen: set = set()
    expected = model.score_video(video, kit.CAPTION)  # (4,)
    try:
        for start in range(0, len(cases), 50):
            batch = cases[start : start + 50]
            for payload in batch:
                fuzz.send_raw(payload)
            answers = fuzz.answers(len(batch), timeout=30)
            assert len(answers) == len(batch) and all(isinstance(a, Reward | Error) for a in answers)
            assert all(a.code in CODES for a in answers if isinstance(a, Error))
            seen |= {a.code if isinstance(a, Error) else "reward" for a in answers}
            episode = f"n{start}"
            for t, frame in enumerate(video):
                neighbour.send(episode, t, frame, last=t == len(video) - 1)
            rewards = neighbour.answers(len(video), timeout=30)
            assert all(isinstance(r, Reward) for r in rewards), rewards
            np.testing.assert_allclose([r.score for r in rewards], expected, atol=1e-5)
        fuzz.nothing_more()
        assert "reward" in seen and len(seen) >= 5, seen  # the cases reach past the first check
        assert server.stats.observations >= len(cases)  # the server counted them all and is still up
    finally:
        fuzz.close()
        neighbour.close()


def sample(strategy, n: int) -> list[bytes]:
    """Up to n examples of a strategy, the same ones every run (derandomized)."""
    out: list[bytes] = []

    @settings(max_examples=n, deadline=None, database=None, suppress_health_check=list(HealthCheck),
              derandomize=True)  # fmt: skip
    @given(strategy)
    def collect(x):
        out.append(x)

    collect()
    return out


def test_a_real_server_answers_every_fuzzed_observation_while_a_neighbour_streams(sessions, serve, kit):
    fuzz_the_server(sessions, serve, kit, sample(payloads(), 200))


@pytest.mark.slow
def test_a_real_server_answers_thousands_of_fuzzed_observations(sessions, serve, kit):
    fuzz_the_server(sessions, serve, kit, sample(payloads(), 5000))
