"""The committed protobuf code matches proto/, and the v1 messages behave as the contract says."""

import pathlib
import subprocess
import sys

from vlc_client import proto

ROOT = pathlib.Path(__file__).resolve().parents[2]
COMMITTED = ROOT / "client" / "src" / "vlc_client" / "proto"


def test_committed_code_is_fresh(tmp_path):
    subprocess.run([sys.executable, str(ROOT / "scripts" / "gen_proto.py"), "--out", str(tmp_path)], check=True)
    fresh = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file())
    assert fresh, "gen_proto.py generated nothing"
    for rel in fresh:
        committed = COMMITTED / rel
        assert committed.exists(), f"{rel} is generated but not committed: run `make proto`"
        assert committed.read_bytes() == (tmp_path / rel).read_bytes(), f"{rel} is stale: run `make proto`"


def test_landed_field_numbers_never_change():
    # Fields keep their numbers once landed (docs/design.md): renumbering breaks every peer.
    expected = {
        "Image": {"height": 1, "width": 2, "encoding": 3, "step": 4, "data": 5},
        "Observation": {
            "actor_id": 1, "episode_id": 2, "step": 3, "caption": 4,
            "image": 5, "stamp_ns": 6, "last": 7, "success": 8, "server_id": 9,
        },
        "Reward": {
            "actor_id": 1, "episode_id": 2, "step": 3, "reward": 4,
            "score": 5, "model_version": 6, "stamp_ns": 7, "server_us": 8, "server_id": 9,
        },
        "Error": {"actor_id": 1, "episode_id": 2, "step": 3, "code": 4, "message": 5, "stamp_ns": 6, "server_id": 7},
        "Status": {"render_json": 15, "render": 16, "max_payload_bytes": 17},
        "EpisodeFeatures": {
            "actor_id": 1, "episode_id": 2, "caption": 3, "model_version": 4, "success": 5,
            "first_success_step": 6, "steps": 7, "feature_shape": 8, "features": 9,
            "feature_spec_json": 10, "scores": 11, "server_id": 12, "stamp_ns": 13,
        },
        "Relabel": {"model_version": 1, "episodes": 2, "stamp_ns": 3},
        "RelabelledEpisode": {"episode_id": 1, "scores": 2, "served_by": 3},
        "RenderSpec": {"camera": 1, "width": 2, "height": 3, "shadows": 4, "reflections": 5, "rotate_180": 6},
    }  # fmt: skip
    for name, fields in expected.items():
        descriptor = getattr(proto, name).DESCRIPTOR
        assert {f.name: f.number for f in descriptor.fields if f.name in fields} == fields, name


def test_observation_round_trip_and_optional_success():
    obs = proto.Observation(
        actor_id="a0", episode_id="e1", step=3, caption="Open a drawer", stamp_ns=7, last=True,
        image=proto.Image(height=2, width=2, encoding="rgb8", step=6, data=bytes(12)),
    )  # fmt: skip
    assert not obs.HasField("success")  # unknown is not False
    obs.success = False
    back = proto.Observation.FromString(obs.SerializeToString())
    assert back == obs and back.HasField("success") and back.success is False


def test_score_reply_carries_result_or_error():
    ok = proto.ScoreReply(scores=[0.5, 1.0], rewards=[0.0, 0.5], model_version="v")
    failed = proto.ScoreReply(error=proto.Error(code=proto.ErrorCode.ERROR_CODE_BAD_IMAGE, message="3x3"))
    assert not ok.HasField("error") and list(ok.rewards) == [0.0, 0.5]
    assert proto.ScoreReply.FromString(failed.SerializeToString()).error.code == proto.ErrorCode.ERROR_CODE_BAD_IMAGE


def test_client_core_imports_no_torch():
    # The client core stays light: importing it must not pull in torch or the simulator.
    code = "import sys, vlc_client.proto, vlc_client.keys, vlc_client.codec, vlc_client.bus, vlc_client.reward_client, vlc_client.render_spec; print('torch' in sys.modules, 'mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    assert out.split() == ["False", "False"]
