"""Results folders that never cost a user a file: claimed first, written aside, moved atomically.

A run writes into a results folder in three steps:

1. :func:`claim`, before anything is simulated, checks the destination and takes it: an
   exclusive lock file beside it (``.NAME.varigain-lock``, held with ``flock`` so that a
   run killed outright leaves no lock that blocks the next one) and a temporary folder beside
   it (``.NAME.tmp-XXXXXXXX``) where every file is written. So a second run with the same
   ``--out`` stops at once with a clear message, and an unwritable, over-long or full
   destination is found before minutes of simulation.
2. The run writes its files into :attr:`Claim.tmp`.
3. :meth:`Claim.commit` writes the manifest (:data:`MANIFEST`: the files and the version) and
   renames the temporary folder into place. ``rename`` never replaces a folder that holds
   anything, so a folder a user created during the run is never replaced: the results then go
   to a new name beside it, and the run says where.

``force`` replaces only a varigain results folder: one with a valid manifest and no file the
manifest does not list, which is not a symbolic link, a mount point, the home folder, the
root, the current folder or one of its ancestors. The old folder is moved aside, the new one
moved in, and then only the files the old manifest lists are deleted, one by one, followed by
``rmdir``, which fails (and keeps the folder) if anything else appeared there meanwhile.
"""

from __future__ import annotations

import json
import math
import os
import secrets
import shutil
import time
from pathlib import Path
from typing import Any

from varigain.errors import OutputError
from varigain.output import files

#: The manifest a results folder carries: what varigain wrote there, and which version.
MANIFEST = ".varigain-results.json"
#: Names of the temporary folder and the lock file beside the destination.
_TMP_SUFFIX = ".tmp-"
_LOCK_SUFFIX = ".varigain-lock"
_TOKEN = 8  # hex characters of the temporary folder's random suffix
#: The longest file name a run writes inside its folder (a controller name has at most
#: 100 characters, see :mod:`varigain.scenario`; ``currents_NAME.png`` is the longest).
LONGEST_INSIDE = 100 + len("currents_.png")


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def _limit(folder: Path, name: str, default: int) -> int:
    try:
        return int(os.pathconf(folder, name))
    except (OSError, ValueError):
        return default


def strict_json(obj: Any) -> str:
    """JSON text that any parser reads: non-finite numbers become ``null``.

    Whoever puts a non-finite number into a document puts the reason beside it (a ``failed``
    or ``..._note`` key); this function only guarantees the file is standard JSON.
    """

    def clean(x: Any) -> Any:
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list | tuple):
            return [clean(v) for v in x]
        return x

    return json.dumps(clean(obj), indent=2, allow_nan=False) + "\n"


def read_manifest(folder: Path) -> dict[str, Any] | None:
    """The manifest of ``folder`` if it is a valid one, else None."""
    try:
        doc = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    files = doc.get("files") if isinstance(doc, dict) else None
    if (
        not isinstance(doc, dict)
        or "varigain" not in doc
        or not isinstance(files, list)
        or not all(
            isinstance(f, str) and f and "/" not in f and f not in (".", "..") for f in files
        )  # fmt: skip
    ):
        return None
    return doc


def _forbidden(real: Path) -> str | None:
    """Why ``real`` (a resolved folder) may never be replaced, or None."""
    if real == Path(real.anchor):
        return "it is the root of the file system"
    try:
        if real == Path.home().resolve():
            return "it is the home folder"
    except RuntimeError:  # no home folder known
        pass
    cwd = Path.cwd().resolve()
    if real == cwd:
        return "it is the current folder"
    if real in cwd.parents:
        return "it holds the current folder"
    if os.path.ismount(real):
        return "it is a mount point"
    return None


def _foreign_entries(folder: Path, manifest: dict[str, Any]) -> list[str]:
    listed = set(manifest["files"]) | {MANIFEST}
    return sorted(p.name for p in folder.iterdir() if p.name not in listed)


def check_replaceable(folder: Path) -> dict[str, Any]:
    """The manifest of ``folder`` if varigain may replace it; else OutputError saying why."""
    if folder.is_symlink():
        raise OutputError(
            f"--force: {folder} is a symbolic link; varigain does not replace links "
            "(give the folder it points to as --out to replace that folder)"
        )
    if not folder.is_dir():
        raise OutputError(f"--force: {folder} exists and is not a folder; varigain replaces "
                          "only results folders it wrote")  # fmt: skip
    why = _forbidden(folder.resolve())
    if why:
        raise OutputError(f"--force: refusing to replace {folder}: {why}")
    manifest = read_manifest(folder)
    if manifest is None:
        raise OutputError(
            f"--force: refusing to replace {folder}: it is not a varigain results folder "
            f"(no valid {MANIFEST} in it); choose another --out"
        )
    foreign = _foreign_entries(folder, manifest)
    if foreign:
        shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5
                                          else "")  # fmt: skip
        raise OutputError(
            f"--force: refusing to replace {folder}: it holds files varigain did not write "
            f"({shown}); move them away or choose another --out"
        )
    return manifest


class Claim:
    """A destination taken for one run: its lock, its temporary folder, and how to finish.

    Use as a context manager: leaving it without :meth:`commit` (by an exception, an
    interrupt or early) removes the temporary folder, the parents :func:`claim` created, and
    the lock.
    """

    def __init__(self, out: Path, force: bool, expected_bytes: int = 0) -> None:
        """Check ``out`` and take it (see :func:`claim`)."""
        self.out = Path(os.path.abspath(out))
        self.force = force
        self.note = ""  # what commit() did that the user should know
        self.elsewhere = False  # commit() put the results under another name
        self._created: list[Path] = []
        self._lock_fd: int | None = None
        self._old: tuple[int, int] | None = None
        self._committed = False
        self._check_name()
        if os.path.lexists(self.out):
            if not force:
                raise OutputError(
                    f"output folder {out} exists; choose another --out or pass --force "
                    "(which replaces only a results folder varigain wrote)"
                )
            check_replaceable(self.out)
            st = self.out.stat()
            self._old = (st.st_dev, st.st_ino)
        parent = self.out.parent
        try:
            self._make_parents(parent)
            self._lock(parent)
            free = shutil.disk_usage(parent).free
            if expected_bytes > free:
                raise OutputError(
                    f"not enough free disk space for the results in {parent}: the run writes "
                    f"about {expected_bytes / 1e6:.0f} MB and {free / 1e6:.0f} MB are free"
                )
            self.tmp = self._make_tmp(parent)
        except BaseException as exc:
            self._undo()
            if isinstance(exc, OSError):
                raise OutputError(
                    f"cannot write results to {out}: {_reason(exc)} ({exc.filename or parent})"
                ) from None
            raise

    # -- checks and claiming ----------------------------------------------------------------
    def _check_name(self) -> None:
        out = self.out
        existing = out.parent
        while not existing.exists():
            existing = existing.parent
        if not existing.is_dir():
            raise OutputError(f"cannot write results to {out}: {existing} is a file, not a "
                              "folder")  # fmt: skip
        name_max = _limit(existing, "PC_NAME_MAX", 255)
        path_max = _limit(existing, "PC_PATH_MAX", 4096)
        # the parts still to be created, and the temporary folder's and lock's longer names
        parts = list(out.relative_to(existing).parts)
        longest = max([len(p.encode()) for p in parts[:-1]] + [
            len(f".{out.name}{_TMP_SUFFIX}".encode()) + _TOKEN,
            len(f".{out.name}{_LOCK_SUFFIX}".encode()),
        ])  # fmt: skip
        if longest > name_max:
            raise OutputError(
                f"cannot write results to {out}: a name in it is too long for the file system "
                f"(the temporary folder's name would have {longest} bytes, at most {name_max})"
            )
        full = len(str(out.parent / f".{out.name}{_TMP_SUFFIX}").encode()) + _TOKEN
        if full + 1 + LONGEST_INSIDE > path_max:
            raise OutputError(
                f"cannot write results to {out}: the path is too long for the file system "
                f"({full + 1 + LONGEST_INSIDE} bytes with the files in it, at most {path_max})"
            )

    def _make_parents(self, parent: Path) -> None:
        missing = []
        p = parent
        while not p.exists():
            missing.append(p)
            p = p.parent
        for p in reversed(missing):
            p.mkdir()
            self._created.append(p)

    def _lock(self, parent: Path) -> None:
        held = " is being written by another varigain run"
        self._lock_fd, self._lock_path = lock_beside(self.out, held)

    def _make_tmp(self, parent: Path) -> Path:
        while True:
            tmp = parent / f".{self.out.name}{_TMP_SUFFIX}{secrets.token_hex(_TOKEN // 2)}"
            try:
                tmp.mkdir(0o777)  # the umask applies, as to every file written inside
                return tmp
            except FileExistsError:
                continue

    # -- finishing ---------------------------------------------------------------------------
    def __enter__(self) -> Claim:
        """The claim itself."""
        return self

    def __exit__(self, kind: object, exc: object, tb: object) -> None:
        """Unless committed (an exception, or left early): remove what it made; release."""
        if not self._committed:
            self._undo()
        self._release()

    def _undo(self) -> None:
        """Remove the temporary folder and the parents this claim made; release the lock."""
        if hasattr(self, "tmp"):
            _remove_own(self.tmp)
        for p in reversed(self._created):
            try:
                p.rmdir()
            except OSError:
                break
        self._release()

    def _release(self) -> None:
        if self._lock_fd is not None:
            files.unlock(self._lock_fd, self._lock_path)
            self._lock_fd = None

    def commit(self, meta: dict[str, Any]) -> Path:
        """Write the manifest and move the results into place; returns where they went.

        Sets :attr:`note` when they went elsewhere or an old folder was kept.
        """
        names = sorted(p.name for p in self.tmp.iterdir())
        doc = {"varigain": meta.pop("varigain", ""), "files": names, "written": time.strftime(
            "%Y-%m-%dT%H:%M:%S%z"), **meta}  # fmt: skip
        files.create(self.tmp / MANIFEST, strict_json(doc))
        self._committed = True  # from here on the results are kept, wherever they land
        if self._old is not None:
            return self._replace()
        try:
            os.rename(self.tmp, self.out)  # fails if a non-empty folder appeared meanwhile
            return self.out
        except OSError:
            return self._elsewhere(f"{self.out} appeared during the run")

    def _replace(self) -> Path:
        try:
            manifest = check_replaceable(self.out)
            st = self.out.stat()
            unchanged = (st.st_dev, st.st_ino) == self._old
        except (OutputError, OSError):
            unchanged = False
        if not unchanged:
            return self._elsewhere(f"{self.out} changed during the run")
        aside = self.out.parent / f".{self.out.name}.old-{secrets.token_hex(_TOKEN // 2)}"
        with files.signals_held():  # never the old folder aside and the new one not in place
            os.rename(self.out, aside)
            os.rename(self.tmp, self.out)
        for name in [*manifest["files"], MANIFEST]:
            try:
                (aside / name).unlink()
            except FileNotFoundError:
                pass
        try:
            aside.rmdir()
        except OSError:
            self.note = (f"the replaced folder is kept as {aside}: files varigain did not "
                         "write appeared in it during the run")  # fmt: skip
        return self.out

    def _elsewhere(self, why: str) -> Path:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        for k in range(1, 1000):
            alt = self.out.with_name(f"{self.out.name}-{stamp}" + (f"-{k}" if k > 1 else ""))
            if os.path.lexists(alt):
                continue
            try:
                os.rename(self.tmp, alt)
            except OSError:
                continue
            self.note = f"{why}, so it was left alone: the results are in {alt} instead"
            self.elsewhere = True
            return alt
        raise OutputError(f"{why}; no free name beside it for the results (kept in {self.tmp})")


def lock_beside(target: Path, held: str) -> tuple[int, Path]:
    """Take ``.NAME.varigain-lock`` beside ``target`` (:func:`varigain.output.files.lock`).

    Returns the descriptor and the lock's path. OutputError when another process holds it
    (``held`` follows the target's name and says who) or the name holds something that is not one
    of varigain's locks (left alone); OSError passes through.
    """
    path = target.parent / f".{target.name}{_LOCK_SUFFIX}"
    try:
        return files.lock(path), path
    except files.Locked:
        raise OutputError(f"{target}{held} (lock {path}); wait for it to finish or choose "
                          "another --out") from None  # fmt: skip
    except files.NotALock as exc:
        raise OutputError(
            f"cannot take {target}: the lock's name is taken: {exc}; varigain leaves it alone "
            "(move it away, or choose another --out)"
        ) from None


def _remove_own(tmp: Path) -> None:
    """Remove a temporary folder this process made: its files, then the folder."""
    try:
        entries = list(tmp.iterdir())
    except OSError:
        return
    for p in entries:
        try:
            p.unlink()
        except OSError:
            pass
    try:
        tmp.rmdir()
    except OSError:
        pass


def claim(out: str | Path, force: bool = False, expected_bytes: int = 0) -> Claim:
    """Check the destination ``out`` and take it for one run (module doc).

    Raises:
        OutputError: ``out`` exists (and ``force`` is off, or it is not a varigain results
            folder), lies below a file, has too long a name, is not writable, is being
            written by another run, or its file system has less than ``expected_bytes`` free.
    """
    if str(out) == "":
        raise OutputError("--out: expected a folder path; got an empty string")
    return Claim(Path(out), force, expected_bytes)
