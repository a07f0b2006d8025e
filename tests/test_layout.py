"""The installed packages are namespaced and depend one way: client <- service <- trainer."""

import ast
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_no_top_level_client_or_service_module_is_installed(tmp_path):
    # Run away from the checkout, so only what is installed can be found.
    code = "import importlib.util as u; print([n for n in ('client', 'service', 'trainer', 'vlc') if u.find_spec(n)])"
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def imported_packages(src: pathlib.Path, skip: str | None = None) -> set[str]:
    names = set()
    for path in src.rglob("*.py"):
        if skip and skip in path.parts:
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names.add(node.module.split(".")[0])
    return names


def test_dependencies_point_one_way():
    client = ROOT / "client" / "src"
    assert not imported_packages(client) & {"vlc_service", "vlc_trainer"}
    # Torch only behind the `actor` extra (SAC's networks), never in the client's core.
    assert "torch" not in imported_packages(client, skip="actor")
    assert "vlc_trainer" not in imported_packages(ROOT / "service" / "src")


def test_a_checkpoints_config_json_is_parsed_only_by_its_owner():
    """CheckpointConfig (service/.../checkpoint_files.py) reads and writes config.json; everything
    else takes its typed fields, so no other source indexes a config by key."""
    owner = ROOT / "service" / "src" / "vlc_service" / "checkpoint_files.py"
    offenders = []
    for root in ("client/src", "service/src", "trainer/src", "scripts"):
        for path in (ROOT / root).rglob("*.py"):
            text = path.read_text()
            if path != owner and ('config["' in text or "config.get(" in text):
                offenders.append(str(path.relative_to(ROOT)))
    assert offenders == []
