"""Generated modules as files: written once, keyed by their source, compiled and cached by numba.

A module's file is its source and a last line with the digest of the varigain files its
import closure reaches (:func:`source_fingerprint`), and its name holds the hash of that text:
a changed kernel never runs stale code, a changed report recompiles nothing, and a file whose
text no longer hashes to its name is not as varigain wrote it (an edit), so it is never
deleted. numba caches the compiled code beside the file.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import json
import os
import re
import stat
import sys
import tempfile
import threading
import types
import warnings
from collections.abc import Iterator
from pathlib import Path


def cache_dir() -> Path:
    """Where generated modules live.

    $VARIGAIN_CACHE_DIR, else ``varigain`` under $NUMBA_CACHE_DIR, else under the user's
    cache folder ($XDG_CACHE_HOME or ~/.cache); :func:`load_generated` falls back to the
    temporary folder when that is not writable.
    """
    explicit = os.environ.get("VARIGAIN_CACHE_DIR")
    if explicit:
        return Path(explicit)
    numba_dir = os.environ.get("NUMBA_CACHE_DIR")
    if numba_dir:
        return Path(numba_dir) / "varigain"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "varigain"


#: Re-entrant: a generated module may load another as it is imported (the loop its unpacker).
_LOCK = threading.RLock()
_MODULES: dict[str, types.ModuleType] = {}


def load_generated(source: str, prefix: str) -> types.ModuleType:
    """Import ``source`` as a module backed by a file in :func:`cache_dir`.

    A file (not ``exec``) because numba caches compiled code per source file: the name holds
    a hash of the file's text (the source and its sources' digest), so different robots or
    versions never share a cache entry, and an existing file is not rewritten (its time stamp
    is part of numba's cache key).
    """
    body = source if source.endswith("\n") else source + "\n"
    text = f"{body}# built on the varigain sources of digest {source_fingerprint(source).hex()}\n"
    stem = f"{prefix}_{_name_digest(text.encode('utf-8'))}"
    with _LOCK:
        if stem in _MODULES:
            return _MODULES[stem]
        path = _write_once(stem, text)
        _prune(path.parent, prefix, keep=stem)
        spec = importlib.util.spec_from_file_location(f"varigain_generated.{stem}", path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
        _MODULES[stem] = module
        return module


#: Generated modules kept per prefix (robot or shape) in the cache folder; older ones (other
#: versions of varigain, other data) are deleted with their compiled code, newest kept.
KEEP_GENERATED = 4


def _name_digest(text: bytes) -> str:
    """The digest a generated module's file name holds: of the file's whole text."""
    return hashlib.sha256(text).hexdigest()[:20]


def _as_written(path: Path) -> bool:
    """Whether the generated module at ``path`` still holds the text its name is the digest of."""
    try:
        return _name_digest(path.read_bytes()) == path.stem.rsplit("_", 1)[1]
    except OSError:
        return False


def _prune(folder: Path, prefix: str, keep: str) -> None:
    """Delete all but the KEEP_GENERATED newest generated modules of ``prefix`` in ``folder``.

    Only files this module wrote, as it wrote them, are touched: ``PREFIX_<20 hex>.py`` whose
    text still hashes to its name (an edited one stays, and so does a file of an older
    varigain, whose name hashed something else), and numba's cache files of those modules in
    ``__pycache__`` (named after the module).
    """
    pattern = re.compile(rf"^{re.escape(prefix)}_[0-9a-f]{{20}}\.py$")
    try:
        ours = [p for p in folder.iterdir() if pattern.match(p.name)]
        ours.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    except OSError:
        return
    for old in ours[KEEP_GENERATED:]:
        if old.stem == keep or not _as_written(old):
            continue
        try:
            old.unlink()
            for cached in (folder / "__pycache__").glob(f"{old.stem}.*.nb[ic]"):
                cached.unlink()
        except OSError:
            continue


def _imported(source: str, package: str) -> frozenset[str]:
    """The varigain modules ``source`` imports, by name.

    ``from varigain.x import y`` gives ``varigain.x`` and ``varigain.x.y`` (a file only when
    ``y`` is a module). Imports under ``if TYPE_CHECKING:`` never run, so they do not count
    (the package's face names its whole API there for type checkers).

    Memoised on a digest of the text, so a file edited while a process runs is parsed afresh
    and a job's closures (one per generated module, and the design cache's) parse each file
    once: one closure of 92 files took 0.78 s, and four of them 2.9 s of a warm
    ``varigain paper``. The digests' imports are kept in :data:`IMPORTS_FILE` too, so that a
    new process parses only the files that changed (the design cache's closure of 101 files
    took 0.27 s of each warm command, in the command's process and in its compile-ahead
    child). An entry is the parse of the very text its digest names, so it cannot be stale.
    """
    key = hashlib.sha256(package.encode() + b"\0" + source.encode()).hexdigest()
    if not _KNOWN_READ:
        _read_known()
    found = _IMPORTS.get(key)
    if found is None:
        found = _IMPORTS[key] = _parsed_imports(source, package)
        _NEW.append(key)
    return found


#: The imports of each text parsed, by its digest (:func:`_imported`).
_IMPORTS: dict[str, frozenset[str]] = {}
_KNOWN_READ: list[bool] = []
_NEW: list[str] = []
#: The file in :func:`cache_dir` that keeps :data:`_IMPORTS` across processes, and the most
#: entries it keeps (the newest: an entry per version of each file ever parsed).
IMPORTS_FILE = "import-closure-parses.json"
MOST_IMPORTS = 2000


def _read_known() -> None:
    """Add the imports kept in :data:`IMPORTS_FILE` to this process's (none if unreadable)."""
    _KNOWN_READ.append(True)
    try:
        kept = json.loads((cache_dir() / IMPORTS_FILE).read_text())
    except (OSError, ValueError):
        return
    if isinstance(kept, dict):
        for key, names in kept.items():
            if isinstance(names, list) and all(isinstance(n, str) for n in names):
                _IMPORTS.setdefault(key, frozenset(names))


def _write_known() -> None:
    """Keep this process's parsed imports in :data:`IMPORTS_FILE` (nothing if it cannot)."""
    if not _NEW:
        return
    _NEW.clear()
    newest = list(_IMPORTS.items())[-MOST_IMPORTS:]
    text = json.dumps({key: sorted(names) for key, names in newest})
    try:
        _place_text(cache_dir() / IMPORTS_FILE, text)
    except OSError:
        pass


def _place_text(path: Path, text: str, replace: bool = True) -> bool:
    """Write ``path`` whole: a temporary file beside it, then moved into place.

    ``replace``: renamed over whatever is there (a link is replaced itself, its target left as
    it is); else hard-linked into place, which fails on an existing entry: False then, and
    nothing written, so a file another process puts there meanwhile is never replaced. A
    concurrent reader sees the old file or the new, and no temporary file is left behind.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        (os.replace if replace else os.link)(tmp, path)
    except FileExistsError:
        return False
    finally:
        Path(tmp).unlink(missing_ok=True)
    return True


def _parsed_imports(source: str, package: str) -> frozenset[str]:
    found: set[str] = set()
    for node in _statements(ast.parse(source).body):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        found.update(n for n in names if n == package or n.startswith(package + "."))
    return frozenset(found)


def _statements(body: list[ast.stmt]) -> Iterator[ast.stmt]:
    """The statements of ``body`` and of every block inside, but an ``if TYPE_CHECKING:``'s.

    Statements only, not every node as ``ast.walk`` gives: imports are statements, and the
    walk over the expressions too took 1.1 s for the package's 110 files against 0.45 s
    (0.27 s of it the parse).
    """
    for node in body:
        test = getattr(node, "test", None)
        if isinstance(node, ast.If) and (
            (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
            or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")
        ):
            yield from _statements(node.orelse)  # the else branch does run
            continue
        yield node
        for field in ("body", "orelse", "finalbody", "handlers", "cases"):
            inner = getattr(node, field, None)
            if isinstance(inner, list):
                yield from _statements(inner)


def import_closure(source: str) -> list[Path]:
    """The varigain source files that code ``source`` runs can reach by imports, sorted.

    A package's ``__init__.py`` counts, as importing from the package runs it.
    """
    root = Path(__file__).resolve().parents[1]
    package = root.name
    seen: set[Path] = set()
    todo = [source]
    while todo:
        for name in _imported(todo.pop(), package):
            parts = name.split(".")[1:]
            for k in range(len(parts) + 1):  # the packages on the way are run too
                base = root.joinpath(*parts[:k])
                for path in (base / "__init__.py", base.with_suffix(".py")):
                    if k and path == base / "__init__.py" and not base.is_dir():
                        continue
                    if path.is_file() and path not in seen:
                        seen.add(path)
                        todo.append(path.read_text())
    _write_known()
    return sorted(seen)


def source_fingerprint(source: str) -> bytes:
    """Hash of the varigain source files the generated module can reach (its import closure).

    The generated module calls into them, and numba's cache only checks the time stamp of the
    calling file, so a change of any of them must give a new generated file; a change of any
    other (the report, the CLI) must not recompile the loops.
    """
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in import_closure(source):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(path.read_bytes())
    return h.digest()


def _private_fallback() -> Path | None:
    """The fallback folder in the temporary directory, if it is safe to use.

    Code is imported from it, so it must be this user's alone: created with owner-only
    permissions, and not used when it is a link, belongs to someone else or others may write
    into it (on a shared machine anyone can create a folder of that name first).
    """
    user = getattr(os, "getuid", lambda: 0)()
    folder = Path(tempfile.gettempdir()) / f"varigain-{user}"
    try:
        folder.mkdir(mode=0o700)
    except FileExistsError:
        pass
    except OSError:
        return None
    try:
        st = os.lstat(folder)
    except OSError:
        return None
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != user or st.st_mode & 0o022:
        return None
    return folder


def _write_once(stem: str, source: str) -> Path:
    """The file of generated module ``stem``, written with ``source`` unless it holds it.

    The name holds the text's digest, so a plain file there with other content is not one
    varigain wrote (an edit, or another program's): it is left as it is, with a warning, and
    the module is written to the private fallback folder instead. A link there is replaced
    (its target is left as it is, :func:`_place_text`).
    """
    for folder in (cache_dir(), None):
        if folder is None and (folder := _private_fallback()) is None:
            break
        path, text = folder / f"{stem}.py", source.encode("utf-8")
        try:
            if path.is_file() and path.read_bytes() == text:
                return path
            if path.is_symlink():
                _place_text(path, source)
            elif not _place_text(path, source, replace=False) and path.read_bytes() != text:
                warnings.warn(f"{path} is not the kernel varigain generates under that name "
                              "(an edit, or another program's file): it is left as it is, "
                              "and the kernel is written to a private folder in the "
                              "temporary directory", stacklevel=3)  # fmt: skip
                continue
            return path
        except OSError:
            continue
    raise OSError(
        f"no writable folder for generated kernels (tried {cache_dir()} and a private folder "
        "in the temporary directory); set VARIGAIN_CACHE_DIR to a folder of yours"
    )
