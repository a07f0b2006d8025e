"""server/follower.py without a bus: which announcements are taken, refused or ignored, and the hand-over."""

import json
import threading

import pytest

from vlc_client.proto import CheckpointAnnounce
from vlc_client.render_spec import RenderSpec
from vlc_service.server.follower import ModelFollower
from vlc_service.streaming import LoadedModel

CORNER_32 = {"camera": "corner", "width": 32, "height": 32}  # what the serving tiny model takes


def announce(version, max_frames=12, render=None, **model) -> CheckpointAnnounce:
    config = {"model": {"max_frames": max_frames, **model}, "render": render or CORNER_32, "version": version}
    return CheckpointAnnounce(version=version, config_json=json.dumps(config), source="test")


@pytest.fixture
def serving(kit):
    model = kit.tiny_model()
    assert model.config.render == RenderSpec.from_dict(CORNER_32)
    return model


def follower_of(serving, kit, events=None, latest=lambda: None):
    loads = []

    def load(a: CheckpointAnnounce) -> LoadedModel:
        loads.append(a.version)
        return kit.tiny_model(seed=1, version=a.version)

    follower = ModelFollower(
        current=lambda: serving, load=load, latest=latest, on_event=[].append if events is None else events.append
    )
    return follower, loads


def test_a_fitting_checkpoint_is_loaded_once_and_taken_once(serving, kit):
    follower, loads = follower_of(serving, kit)
    frames = serving.frames
    follower.consider(announce("vlc-new", max_frames=frames))
    follower.consider(announce("vlc-new", max_frames=frames))  # announced again: already known
    taken = follower.take()
    assert taken.version == "vlc-new" and loads == ["vlc-new"]
    assert follower.take() is None


def test_the_serving_version_is_never_loaded_again(serving, kit):
    follower, loads = follower_of(serving, kit)
    follower.consider(announce(serving.version, max_frames=serving.frames))
    assert loads == [] and follower.take() is None


@pytest.mark.parametrize(
    "changes, says",
    [
        ({"render": {"camera": "corner", "width": 64, "height": 64}}, "64px frames"),
        ({"max_frames": 16}, "16 frames per window"),
        ({"render": {"camera": "topview", "width": 32, "height": 32}}, "trained on renders"),
        ({"render": {"camera": "behind", "width": 32, "height": 32}}, "bad render spec: unknown camera 'behind'"),
        ({"render": {"camera": "corner", "width": 32, "height": 48}}, "takes square frames"),
        ({"image_size": 48}, "trained on 48x48 frames, its render spec makes 32x32"),  # an older file's own size
    ],
)
def test_a_checkpoint_that_does_not_fit_the_actors_is_refused_unloaded(serving, kit, changes, says):
    events = []
    follower, loads = follower_of(serving, kit, events)
    follower.consider(announce("vlc-other", **{"max_frames": serving.frames, **changes}))
    assert loads == [] and follower.take() is None
    (event,) = events
    assert event.startswith("rejected vlc-other") and says in event


def test_an_announcement_that_is_not_json_is_refused(serving, kit):
    events = []
    follower, loads = follower_of(serving, kit, events)
    follower.consider(CheckpointAnnounce(version="vlc-bad", config_json="{nope"))
    assert loads == [] and "not JSON" in events[0]


def test_the_thread_takes_the_latest_model_first_and_stops_when_told(serving, kit):
    follower, loads = follower_of(serving, kit, latest=lambda: announce("vlc-latest", max_frames=serving.frames))
    stop = threading.Event()
    thread = threading.Thread(target=follower.run, args=(stop,))
    thread.start()
    stop.set()
    thread.join(timeout=5)
    assert not thread.is_alive() and loads == ["vlc-latest"]
