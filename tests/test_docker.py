"""docker/: what can be checked without Docker. The Zenoh configs are loaded by Zenoh itself
(strict: an unknown key or value fails) and run on loopback; compose.yaml and the Dockerfile
are parsed, and every command they give our CLIs is parsed by those CLIs' own argument
parser. Building and running the images needs Docker, which this machine cannot run."""

import pathlib
import queue
import time

import pytest
import zenoh

from vlc_client.bus import BusConfig, open_session

DOCKER = pathlib.Path(__file__).resolve().parents[1] / "docker"
CONFIGS = sorted((DOCKER / "zenoh").glob("*.json5"))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_every_zenoh_config_is_valid_for_our_zenoh(path):
    zenoh.Config.from_file(str(path))


def received(session, key, timeout=1.0):
    inbox = queue.Queue()
    sub = session.declare_subscriber(key, lambda s: inbox.put(s.payload.to_bytes()))
    return inbox, sub


def test_the_router_config_routes_vlc_keys_and_nothing_else(endpoint, kit):
    router = open_session(BusConfig(mode="router", zenoh_config=DOCKER / "zenoh" / "router.json5", listen=(endpoint,)))
    client = BusConfig(mode="client", zenoh_config=DOCKER / "zenoh" / "client.json5", connect=(endpoint,))
    a, b = open_session(client), open_session(client)
    server = None
    try:
        vlc_inbox, vlc_sub = received(b, "vlc/test/ping")
        other_inbox, other_sub = received(b, "other/ping")
        time.sleep(0.3)
        for _ in range(3):
            a.put("vlc/test/ping", b"allowed")
            a.put("other/ping", b"denied")
        assert vlc_inbox.get(timeout=5) == b"allowed"
        time.sleep(0.3)
        assert other_inbox.empty()  # the access control dropped it
        # The whole protocol (subscriptions, publications, liveliness, queries) passes.
        from vlc_service.server import CriticServer

        server = CriticServer(a, kit.tiny_model(), namespace=kit.NS, server_id="acl", follow_models=False).start()
        kit.wait_for_server(b, "acl")
        actor = kit.Actor(b)
        for t, frame in enumerate(kit.frames(3)):
            actor.send("e", t, frame)
        assert len(actor.answers(3)) == 3
        actor.close()
        vlc_sub.undeclare()
        other_sub.undeclare()
    finally:
        if server is not None:
            server.close()
        a.close()
        b.close()
        router.close()


def make_certificates(directory):
    """A CA and router/client certificates it signs (openssl), for the TLS configs on loopback."""
    import subprocess

    def run(*argv):
        subprocess.run(["openssl", *argv], check=True, capture_output=True, cwd=directory)

    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca-key.pem", "-out", "ca.pem", "-days", "2",
        "-subj", "/CN=vlc-test-ca")  # fmt: skip
    for name in ("router", "client"):
        (directory / f"{name}.ext").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
        run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{name}-key.pem", "-out", f"{name}.csr",
            "-subj", f"/CN={name}")  # fmt: skip
        run("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca-key.pem", "-CAcreateserial",
            "-out", f"{name}.pem", "-days", "2", "-extfile", f"{name}.ext")  # fmt: skip


def tls_config(name, certs, endpoint_key, endpoint):
    import json

    config = zenoh.Config.from_file(str(DOCKER / "zenoh" / name))
    tls = json.loads(config.get_json("transport/link/tls"))
    for key, value in tls.items():
        if isinstance(value, str) and value.startswith("/certs/"):
            config.insert_json5(f"transport/link/tls/{key}", json.dumps(str(certs / value.removeprefix("/certs/"))))
    config.insert_json5(endpoint_key, json.dumps([endpoint]))
    return config


def test_the_tls_configs_connect_with_mutual_authentication(tmp_path, endpoint):
    make_certificates(tmp_path)
    port = endpoint.rsplit(":", 1)[1]
    router = zenoh.open(tls_config("router-tls.json5", tmp_path, "listen/endpoints", f"tls/127.0.0.1:{port}"))
    client = zenoh.open(tls_config("client-tls.json5", tmp_path, "connect/endpoints", f"tls/localhost:{port}"))
    other = zenoh.open(tls_config("client-tls.json5", tmp_path, "connect/endpoints", f"tls/localhost:{port}"))
    try:
        inbox, sub = received(other, "vlc/test/tls")
        time.sleep(0.3)
        client.put("vlc/test/tls", b"over tls")
        assert inbox.get(timeout=5) == b"over tls"
        sub.undeclare()
    finally:
        other.close()
        client.close()
        router.close()


def dockerfile_targets():
    """{target: its ENTRYPOINT and CMD as lists} of docker/Dockerfile."""
    import json

    targets, current = {}, None
    for line in (DOCKER / "Dockerfile").read_text().splitlines():
        words = line.split()
        if words[:1] == ["FROM"] and "AS" in words:
            current = words[words.index("AS") + 1]
            targets[current] = {}
        elif words[:1] in (["ENTRYPOINT"], ["CMD"]) and current:
            targets[current][words[0].lower()] = json.loads(line.split(None, 1)[1])
    return targets


def our_cli(program):
    """The config dataclass behind one of our commands."""
    if program == "vlc-server":
        from vlc_service.server.cli import Args
    elif program == "vlc-actor":
        from vlc_client.actor.cli import Args
    elif program == "vlc-train":
        from vlc_trainer.train import Args
    else:
        raise AssertionError(f"{program} is not one of our commands")
    return Args


def container_path(path):
    """Where a path inside our images comes from in the repository."""
    assert path.startswith("/etc/vlc/zenoh/"), path
    return DOCKER / "zenoh" / path.removeprefix("/etc/vlc/zenoh/")


def test_compose_services_use_dockerfile_targets_and_commands_our_clis_accept():
    import subprocess
    import sys

    import tyro
    import yaml

    compose = yaml.safe_load((DOCKER / "compose.yaml").read_text())
    targets = dockerfile_targets()
    assert set(targets) == {"base", "server", "actor", "trainer"}
    services = compose["services"]
    assert {"router", "server", "actor-reach", "actor-button", "trainer", "rerun"} <= set(services)
    assert services["router"]["image"].startswith("eclipse/zenoh:")
    for name, service in services.items():
        for volume in service.get("volumes", []):
            host = volume.split(":")[0]
            if host.startswith("./"):
                assert (DOCKER / host).exists(), f"{name} mounts {host}, which is not in docker/"
        for port in service.get("ports", []):
            assert port.startswith("127.0.0.1:"), f"{name} publishes {port} beyond loopback"
        if "build" not in service:
            continue
        assert service["build"]["dockerfile"] == "docker/Dockerfile" and service["build"]["target"] in targets
        target = targets[service["build"]["target"]]
        entrypoint = service.get("entrypoint", target["entrypoint"])
        command = service.get("command", target.get("cmd", []))
        if entrypoint == ["rerun"]:
            usage = subprocess.run([str(pathlib.Path(sys.executable).parent / "rerun"), "--help"],
                                   capture_output=True, text=True).stdout  # fmt: skip
            assert all(f"  {flag} " in usage or f"  {flag}\n" in usage for flag in command if flag.startswith("--"))
            continue
        args = tyro.cli(our_cli(entrypoint[0]), args=command)  # SystemExit on an unknown flag
        bus = args.publishing.bus if hasattr(args, "publishing") else args.bus
        assert bus.zenoh_config is not None and container_path(str(bus.zenoh_config)).is_file(), name
        rerun = getattr(args, "rerun", None) or "off"
        assert rerun == "off" or "//rerun:9876/" in rerun, f"{name} logs to {rerun}, not the rerun service"
    for target in ("server", "actor"):  # the images' own default commands parse too
        args = tyro.cli(our_cli(targets[target]["entrypoint"][0]), args=targets[target]["cmd"])
        assert container_path(str(args.bus.zenoh_config)).is_file()
    router_config = services["router"]["command"][-1]
    assert (DOCKER / "zenoh" / pathlib.Path(router_config).name).is_file()
