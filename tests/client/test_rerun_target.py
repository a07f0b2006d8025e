"""vlc_client.rerun_target: where Rerun data goes, and a `serve` viewer that listens on loopback only."""

import urllib.request

import pytest

from vlc_client.bus import free_loopback_endpoint
from vlc_client.rerun_target import RerunTarget, open_recording


def free_port() -> int:
    return int(free_loopback_endpoint().rsplit(":", 1)[1])


def listening_on(port: int) -> set[str]:
    """The local addresses (hex, as /proc/net/tcp writes them) with a socket listening on `port`."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in open(table).read().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.rsplit(":", 1)
            if state == "0A" and int(hex_port, 16) == port:
                found.add(address)
    return found


@pytest.mark.parametrize(
    "spec, target",
    [
        ("off", RerunTarget("off")),
        ("serve", RerunTarget("serve")),
        ("serve:9091:9877", RerunTarget("serve", "9091:9877")),
        ("save:runs/x.rrd", RerunTarget("save", "runs/x.rrd")),
        ("connect:rerun+http://h:1/proxy", RerunTarget("connect", "rerun+http://h:1/proxy")),
    ],
)
def test_specs_parse(spec, target):
    assert RerunTarget.parse(spec) == target and target.bind == "127.0.0.1"


@pytest.mark.parametrize("spec", ["serve:1", "serve:0:1", "save:", "print"])
def test_bad_specs_are_refused(spec):
    with pytest.raises(ValueError, match="--rerun"):
        RerunTarget.parse(spec)


@pytest.mark.parametrize("bind, address", [("127.0.0.1", "0100007F"), ("0.0.0.0", "00000000")])
def test_serve_listens_where_it_is_told_and_loopback_by_default(bind, address):
    import rerun as rr

    web, grpc = free_port(), free_port()
    opened = open_recording(RerunTarget("serve", f"{web}:{grpc}", bind=bind), "test")
    try:
        assert listening_on(web) == {address} and listening_on(grpc) == {address}
        opened.stream.log("x", rr.Scalars(1.0))
        assert urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=5).status == 200
        assert opened.where.startswith("http://") and f":{web}/?url=rerun+http://" in opened.where
    finally:
        opened.close()
    assert opened.viewer.poll() is not None and not listening_on(web)  # closing stops the viewer


def test_a_taken_port_is_refused_before_anything_starts():
    import socket

    with socket.socket() as blocker:
        blocker.bind(("127.0.0.1", 0))
        blocker.listen()
        taken = blocker.getsockname()[1]
        with pytest.raises(ValueError, match=f"port\\(s\\) {taken} already in use"):
            open_recording(RerunTarget("serve", f"{taken}:{free_port()}"), "test")
