"""Opening sessions: loopback and no multicast unless asked, config files, clear errors."""

import json

import pytest

from vlc_client.bus import BusConfig, open_session


def config_of(bus: BusConfig) -> dict:
    config = bus.to_zenoh()
    return {
        "mode": json.loads(config.get_json("mode")),
        "listen": json.loads(config.get_json("listen/endpoints")),
        "connect": json.loads(config.get_json("connect/endpoints")),
        "multicast": json.loads(config.get_json("scouting/multicast/enabled")),
    }


def test_defaults_stay_on_loopback_with_multicast_off():
    got = config_of(BusConfig())
    assert got["mode"] == "peer" and got["multicast"] is False
    assert got["listen"] == ["tcp/127.0.0.1:0"]  # never Zenoh's own tcp/[::]:0 on every interface


def test_flags_are_applied_over_a_config_file(tmp_path):
    path = tmp_path / "zenoh.json5"
    path.write_text('{ mode: "client", connect: { endpoints: ["tcp/10.0.0.1:7447"] } }')
    got = config_of(BusConfig(zenoh_config=path, mode="client"))
    assert got["mode"] == "client" and got["connect"] == ["tcp/10.0.0.1:7447"]
    got = config_of(BusConfig(zenoh_config=path, mode="client", connect=("tcp/127.0.0.1:7000",)))
    assert got["connect"] == ["tcp/127.0.0.1:7000"]


def test_a_missing_or_bad_config_file_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        BusConfig(zenoh_config=tmp_path / "nope.json5").to_zenoh()
    (tmp_path / "bad.json5").write_text("{ mode: ")
    with pytest.raises(ValueError, match="bad Zenoh config file"):
        BusConfig(zenoh_config=tmp_path / "bad.json5").to_zenoh()


def test_an_unparsable_endpoint_is_a_clear_error():
    with pytest.raises(ValueError, match="cannot open a Zenoh peer session on tcp/not-an-endpoint"):
        open_session(BusConfig(listen=("tcp/not-an-endpoint",)))


def test_a_default_endpoint_never_overrides_what_was_given(tmp_path):
    from vlc_client.bus import DEFAULT_ENDPOINT

    assert BusConfig().or_default(connect=(DEFAULT_ENDPOINT,)).connect == (DEFAULT_ENDPOINT,)
    given = BusConfig(connect=("tcp/127.0.0.1:9000",))
    assert given.or_default(connect=(DEFAULT_ENDPOINT,)) == given
    from_file = BusConfig(zenoh_config=tmp_path / "z.json5")
    assert from_file.or_default(connect=(DEFAULT_ENDPOINT,)) == from_file  # the file's endpoints stand
