"""Every install command the README and docs/ give can work from a clone: a pip line installs
only the clone's own packages (by path, with extras they declare) or packages the lock pins, and
every make target named exists. `make install` itself is what CI (.ci/run) runs first."""

import pathlib
import re
import shlex

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), ROOT / "models" / "README.md"]


def pip_lines():
    for doc in DOCS:
        for n, line in enumerate(doc.read_text().splitlines(), 1):
            for match in re.finditer(r"pip install ([^`#\n]+)", line):
                yield f"{doc.relative_to(ROOT)}:{n}", match.group(1).strip()


def locked() -> set[str]:
    names = set()
    for line in (ROOT / "requirements.lock").read_text().splitlines():
        if "==" in line and not line.startswith(" "):
            names.add(line.split("==")[0].strip().lower())
    return names


def extras(package: pathlib.Path) -> set[str]:
    """The extras a pyproject.toml declares (read by hand: tomllib is 3.11+, and we support 3.10)."""
    text = (package / "pyproject.toml").read_text()
    section = text.split("[project.optional-dependencies]", 1)[1].split("\n[", 1)[0] if "optional-dep" in text else ""
    return set(re.findall(r"^([A-Za-z][\w-]*)\s*=", section, re.M))


@pytest.mark.parametrize(("where", "args"), list(pip_lines()))
def test_each_pip_line_installs_the_clones_packages_or_locked_ones(where, args):
    pinned = locked()
    for word in shlex.split(args):
        if word.startswith("-") or word in ("|", "&&"):
            continue
        spec = re.match(r"^(?P<name>[^\[=<>]+)(\[(?P<extras>[^\]]+)\])?", word)
        name = spec.group("name")
        if name.startswith((".", "/")):  # a package of the clone, by path
            package = (ROOT / name).resolve()
            assert (package / "pyproject.toml").is_file(), f"{where}: {word} is no package of the clone"
            wanted = set((spec.group("extras") or "").split(",")) - {""}
            assert wanted <= extras(package), f"{where}: {word} asks for extras {package.name} does not declare"
        else:
            assert name.lower() in pinned, f"{where}: {word} is neither a path in the clone nor pinned in the lock"


def test_every_make_target_the_docs_name_exists():
    targets = set(re.findall(r"^([a-z][\w-]*):", (ROOT / "Makefile").read_text(), re.M))
    named = {(doc.name, t) for doc in DOCS for t in re.findall(r"`make ([a-z][\w-]*)", doc.read_text())}
    assert named, "no make target found in the docs"
    missing = sorted((doc, t) for doc, t in named if t not in targets)
    assert not missing, f"make targets the docs name that the Makefile lacks: {missing}"
