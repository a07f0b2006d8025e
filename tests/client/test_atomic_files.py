"""A file written through atomic_files is the old one or the new one, never a torn one."""

import pytest

from vlc_client.atomic_files import replacing, write_bytes, write_text


def test_a_finished_write_replaces_the_file_and_leaves_no_temporary_behind(tmp_path):
    path = tmp_path / "config.json"
    path.write_text("old")
    write_text(path, "new")
    assert path.read_text() == "new"
    write_bytes(path, b"\x00bytes", fsync=True)
    assert path.read_bytes() == b"\x00bytes" and sorted(p.name for p in tmp_path.iterdir()) == ["config.json"]


def test_a_write_that_fails_keeps_the_old_file_and_removes_its_temporary(tmp_path):
    path = tmp_path / "model.safetensors"
    path.write_text("old")
    with pytest.raises(RuntimeError, match="stopped"):
        with replacing(path) as tmp:
            tmp.write_text("half of the new")
            assert tmp.parent == path.parent and tmp.name.startswith(".model.safetensors.tmp-")
            raise RuntimeError("stopped mid-write")
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["model.safetensors"]
    with pytest.raises(RuntimeError):
        with replacing(tmp_path / "new.json"):
            raise RuntimeError("before anything was written")
    assert not (tmp_path / "new.json").exists()
