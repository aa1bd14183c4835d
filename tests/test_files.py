"""No write follows a link or truncates a file varigain did not write (varigain.output.files).

Each test plants a victim, a file of the user's, and a link or a file at the name varigain
writes, then checks that the victim is unchanged byte for byte and that the outcome is the
one documented: a clear refusal (exit 2 naming the file) or the write going around it.
"""

import json
import os
import signal

import pytest

from varigain.app.cli import main
from varigain.errors import OutputError
from varigain.output import files, folders
from varigain.sweep.report import redraw
from varigain.sweep.store import Store

PRECIOUS = "precious, not varigain's\n"


def _victim(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text(PRECIOUS)
    return victim


def test_create_refuses_a_planted_link_and_a_planted_file(tmp_path):
    victim = _victim(tmp_path)
    link = tmp_path / "new.json"
    link.symlink_to(victim)
    with pytest.raises(FileExistsError):
        files.create(link, "overwritten")
    dangling = tmp_path / "dangling.json"
    dangling.symlink_to(tmp_path / "nowhere")
    with pytest.raises(FileExistsError):
        files.create(dangling, "created through the link")
    with pytest.raises(FileExistsError):
        files.create(victim, "overwritten")
    assert victim.read_text() == PRECIOUS and not (tmp_path / "nowhere").exists()


def test_replace_puts_a_file_in_place_of_a_link_and_leaves_its_target(tmp_path):
    victim = _victim(tmp_path)
    link = tmp_path / "report.md"
    link.symlink_to(victim)
    files.replace(link, "new report\n")
    assert not link.is_symlink() and link.read_text() == "new report\n"
    assert victim.read_text() == PRECIOUS
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.md", "victim.txt"]


def test_a_failed_write_leaves_no_partial_file(tmp_path, monkeypatch):
    def full(fd, data):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "write", full)
    with pytest.raises(OSError, match="No space"):
        files.create(tmp_path / "a.json", "x" * 100)
    with pytest.raises(OSError, match="No space"):
        files.replace(tmp_path / "b.json", "x" * 100)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("plant", ["symlink", "dangling", "file", "hardlink", "pid-hardlink"])
def test_a_results_lock_that_is_not_varigains_is_refused_and_left_alone(tmp_path, capsys, plant):
    """The critical case: a link at the lock's name made varigain write its PID into the
    link's target. Now every foreign entry there is refused, exit 2, and nothing changes."""
    victim = _victim(tmp_path)
    lock = tmp_path / ".r.varigain-lock"
    if plant == "symlink":
        lock.symlink_to(victim)
    elif plant == "dangling":
        lock.symlink_to(tmp_path / "nowhere")
    elif plant == "file":
        lock.write_text(PRECIOUS)
    elif plant == "hardlink":
        os.link(victim, lock)
    else:  # a hard link to a file that reads like a lock: still someone else's file
        victim.write_text("4242\n")
        os.link(victim, lock)
    before = victim.read_text()
    args = ["run", "planar", "--out", str(tmp_path / "r"), "--no-checks"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert str(lock) in err and "not a varigain lock file" in err and "Traceback" not in err
    assert victim.read_text() == before and not (tmp_path / "nowhere").exists()
    assert os.path.lexists(lock) and not (tmp_path / "r").exists()
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]


def test_a_lock_held_by_another_run_is_refused_and_a_stale_one_taken(tmp_path):
    path = tmp_path / ".x.lock"
    fd = files.lock(path)
    assert path.read_text() == f"{os.getpid()}\n"
    with pytest.raises(files.Locked):
        files.lock(path)
    files.unlock(fd, path)
    assert not path.exists()
    path.write_text("99999\n")  # left by a run killed outright
    fd = files.lock(path)
    assert path.read_text() == f"{os.getpid()}\n"
    files.unlock(fd, path)


def test_a_planted_link_in_the_temporary_folder_is_not_followed(tmp_path):
    victim = _victim(tmp_path)
    with folders.claim(tmp_path / "r") as c:
        (c.tmp / folders.MANIFEST).symlink_to(victim)
        with pytest.raises(FileExistsError):
            c.commit({"varigain": "test"})
    assert victim.read_text() == PRECIOUS


def test_the_force_swap_holds_off_signals_between_its_two_renames(tmp_path, monkeypatch):
    """A SIGINT between the two renames of --force would leave the old folder aside and the
    new one not in place; it is held until both are done."""
    out = tmp_path / "r"
    renames, real = [], os.rename

    def rename(src, dst):
        renames.append(signal.pthread_sigmask(signal.SIG_BLOCK, []))
        real(src, dst)

    for forced in (False, True):
        with folders.claim(out, force=forced) as c:
            (c.tmp / "a.txt").write_text("x")
            if forced:
                monkeypatch.setattr(os, "rename", rename)
            c.commit({"varigain": "test"})
    assert len(renames) == 2
    assert all({signal.SIGINT, signal.SIGTERM} <= mask for mask in renames)
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, [])
    assert (out / "a.txt").read_text() == "x"


def test_the_stores_writers_go_around_links_planted_at_their_names(tmp_path):
    """The store's manifest, chunks, records, invalid.json and report.md: links planted at the
    names the old writers used (and at the files themselves) are never followed."""
    victim = _victim(tmp_path)
    path = tmp_path / "store"
    path.mkdir()
    (path / "sweep.json").symlink_to(victim)
    with pytest.raises(OutputError):  # a link there is no store of varigain's
        Store.open(path)
    (path / "sweep.json").unlink()
    store = Store.open(path, "test")
    for name in (".report.md.tmp", ".invalid.json.tmp", "invalid.json", "report.md"):
        (path / name).symlink_to(victim)
    (path / "records").mkdir()
    (path / "records" / ".k.npz.tmp").symlink_to(victim)
    (path / "records" / "k.npz").symlink_to(victim)
    store.append([{"key": "k", "status": "failed", "controller": "c", "error": "boom",
                   "npz": b"records"}])  # fmt: skip
    store.write_invalid([])
    redraw(path)
    assert victim.read_text() == PRECIOUS
    assert (path / "records" / "k.npz").read_bytes() == b"records"
    assert not (path / "invalid.json").is_symlink() and not (path / "report.md").is_symlink()
    assert len(store.chunks()) == 1


def test_a_file_at_a_generated_kernels_name_that_varigain_did_not_write_is_left_alone(
        tmp_path, monkeypatch):  # fmt: skip
    """The name holds the source's digest, so other content there is someone else's: kept as
    it is, with a warning naming it, and the module is written to the private folder."""
    import tempfile

    from varigain.jit.cache import _write_once

    cache = tmp_path / "cache"
    cache.mkdir()
    monkeypatch.setenv("VARIGAIN_CACHE_DIR", str(cache))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    theirs = cache / "loop_probe.py"
    theirs.write_text(PRECIOUS)
    with pytest.warns(UserWarning, match=r"loop_probe\.py is not the kernel varigain generates"):
        path = _write_once("loop_probe", "X = 1\n")
    assert theirs.read_text() == PRECIOUS
    assert path.parent != cache and path.read_text() == "X = 1\n"
    mine = cache / "loop_mine.py"
    assert _write_once("loop_mine", "Y = 2\n") == mine and mine.read_text() == "Y = 2\n"
    stamp = mine.stat().st_mtime_ns
    assert _write_once("loop_mine", "Y = 2\n") == mine and mine.stat().st_mtime_ns == stamp
    assert sorted(p.name for p in cache.iterdir()) == ["loop_mine.py", "loop_probe.py"]


def test_the_design_and_code_caches_replace_a_planted_link_and_leave_its_target(tmp_path,
                                                                               monkeypatch):  # fmt: skip
    from varigain.app import auto_design
    from varigain.jit.cache import _write_once

    victim = _victim(tmp_path)
    cache = tmp_path / "cache"
    cache.mkdir()
    entry = cache / "0123.json"
    entry.symlink_to(victim)
    auto_design._write(entry, {"a_max_m_s2": [1.0]}, print)
    assert victim.read_text() == PRECIOUS and not entry.is_symlink()
    monkeypatch.setenv("VARIGAIN_CACHE_DIR", str(cache))
    module = cache / "loop_probe.py"
    module.symlink_to(victim)
    assert _write_once("loop_probe", "X = 1\n") == module
    assert victim.read_text() == PRECIOUS and module.read_text() == "X = 1\n"
    assert not module.is_symlink()
    from varigain.jit import cache as code_cache

    parses = cache / code_cache.IMPORTS_FILE
    parses.symlink_to(victim)
    monkeypatch.setattr(code_cache, "_IMPORTS", {})
    monkeypatch.setattr(code_cache, "_KNOWN_READ", [])
    code_cache.import_closure("import varigain.errors\n")
    assert victim.read_text() == PRECIOUS and not parses.is_symlink()
    assert json.loads(parses.read_text())
