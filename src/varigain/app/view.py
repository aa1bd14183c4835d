"""``varigain view``: serve the 3-D replay of a results folder or of a sweep store's point.

A results folder carries its replay (``replay.html``, written by the run when the view extra
is installed). A store's point has its run and its scenario in ``records/`` (``varigain
sweep --records``): the replay is drawn from them. Either is served on 127.0.0.1 only, from
memory, until Ctrl-C; nothing is written.
"""

from __future__ import annotations

import errno
import http.server
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

from varigain.errors import ConfigError, OutputError, VarigainError
from varigain.output import folders, replay
from varigain.sim.result import Result
from varigain.sweep.store import MANIFEST as STORE_MANIFEST
from varigain.sweep.store import Store

#: The port a replay is served on unless --port says another.
DEFAULT_PORT = 7070


@dataclass(frozen=True)
class Replay:
    """A page to serve, its laws, and what it shows (for the command's line)."""

    page: str
    laws: tuple[str, ...]
    what: str


def _is_store(folder: Path) -> bool:
    """A sweep's store, as :meth:`Store.check` reads it (which refuses any other folder)."""
    try:
        return Store.check(folder)
    except OutputError:
        return False


def of_results(folder: Path) -> Replay:
    """The replay a results folder carries; refused when it is none, or has none."""
    manifest = folders.read_manifest(folder) if folder.is_dir() else None
    if manifest is None:
        why = (
            "it does not exist"
            if not folder.exists()
            else (f"it has no valid {folders.MANIFEST}: not a results folder varigain wrote")
        )
        raise ConfigError(f"varigain view {folder}: expected a results folder (varigain run "
                          f"or paper) or a sweep store with --point KEY; {why}")  # fmt: skip
    if "replay.html" not in manifest["files"]:
        raise ConfigError(f"varigain view {folder}: the folder has no replay.html: it was "
                          "written without the view extra; pip install 'varigain[view]' and "
                          "run the scenario again")  # fmt: skip
    laws = tuple(f.removesuffix(".npz") for f in manifest["files"] if f.endswith(".npz"))
    page = (folder / "replay.html").read_text(encoding="utf-8")
    return Replay(page, laws, f"the results in {folder}")


def of_point(folder: Path, key: str) -> Replay:
    """The replay of a store's point ``key``, drawn from its records and its scenario."""
    from varigain.scenario import build

    if not _is_store(folder):
        raise ConfigError(f"varigain view {folder} --point {key}: expected a sweep store "
                          f"(with {STORE_MANIFEST}); it is not one")  # fmt: skip
    store = Store(folder)
    npz, doc_file = store.records(key), store.records(key, ".json")
    if not npz.is_file() or not doc_file.is_file():
        kept = sorted(p.stem for p in (folder / "records").glob("*.json"))
        hint = (f"points with records: {', '.join(kept[:5])}{' ...' if len(kept) > 5 else ''}"
                if kept else "this store has none: run the sweep with --records")  # fmt: skip
        raise ConfigError(f"varigain view {folder} --point {key}: the point has no records "
                          f"(records/{key}.npz and .json); {hint}")  # fmt: skip
    res = Result.load(npz)
    try:
        doc = json.loads(doc_file.read_text(encoding="utf-8"))
        exp = build(doc)
    except (ValueError, VarigainError) as exc:
        raise ConfigError(f"varigain view {folder} --point {key}: its scenario "
                          f"({doc_file.name}) does not build: {exc}") from None  # fmt: skip
    contact = exp.plant.contact if exp.plant.contact.enabled else None
    title = f"varigain: {exp.name}, point {key} ({res.controller})"
    scene = replay.Scene(exp.plant.robot, {res.controller: res}, contact, title, exp.task.axes)
    return Replay(replay.page(scene), (res.controller,), f"point {key} of {folder}")


def serve(rp: Replay, port: int, controller: str | None, say: Callable[[str], None]) -> None:
    """Serve ``rp`` on 127.0.0.1:``port`` until interrupted.

    Raises:
        ConfigError: ``controller`` is not one of the replay's laws.
        OutputError: the port is in use or cannot be bound.
    """
    if controller is not None and controller not in rp.laws:
        raise ConfigError(f"--controller {controller!r} is not in {rp.what}; expected one of: "
                          f"{', '.join(rp.laws)}")  # fmt: skip
    if not 0 < port < 65536:
        raise ConfigError(f"--port: expected a port from 1 to 65535; got {port}")
    body = rp.page.encode("utf-8")

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:  # noqa: N802 (the http.server's name)
            if self.path.split("?")[0] not in ("/", "/replay.html"):
                self.send_error(404, "only the replay is served here: /")
                return
            self.send_response(200)
            self.send_header("Content-Type", "text/html; charset=utf-8")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            try:
                self.wfile.write(body)
            except (BrokenPipeError, ConnectionResetError):  # the browser left mid-page
                return

        def log_message(self, *_: object) -> None:  # a browser's requests are not progress
            return

    try:
        server = http.server.ThreadingHTTPServer(("127.0.0.1", port), Handler)
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise OutputError(f"--port {port}: the port is in use; choose another with "
                              "--port N") from None  # fmt: skip
        raise OutputError(f"--port {port}: cannot serve on it: {exc.strerror or exc}") from None
    query = f"?controller={quote(controller)}" if controller else ""
    say(f"replay of {rp.what} at http://127.0.0.1:{port}/{query} (Ctrl-C to stop)")
    try:
        server.serve_forever(poll_interval=0.2)
    finally:
        server.server_close()
