"""A sweep's store: a folder of Parquet chunks, one per finished task, and a manifest.

Each chunk is written whole (a new temporary file that no link or planted file can divert,
:mod:`varigain.output.files`, then renamed), so a reader never sees half a
chunk and an interrupted sweep leaves only complete ones. A folder is a store only if it holds
the manifest ``sweep.json`` that :meth:`Store.open` wrote; any other non-empty folder is
refused. Chunks are never deleted or rewritten (a point retried after a failure adds a row;
:meth:`Store.frame` keeps its newest outcome); the manifest, invalid.json and report.md are
the store's own and are renewed by each run.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from varigain.errors import OutputError
from varigain.output import files

MANIFEST = "sweep.json"
#: A chunk's name: this prefix, then the first 32 hex digits of its contents' SHA-256.
CHUNK = "chunk-"
#: Where damaged chunks are set aside, inside the store.
QUARANTINE = "quarantine"
#: The manifest's first key, so that a folder is recognised as a store.
SIGNATURE = "varigain sweep store"


@dataclass(frozen=True)
class Store:
    """The store at ``path``: chunks under ``path/rows``."""

    path: Path

    @staticmethod
    def check(path: Path) -> bool:
        """Whether ``path`` is a store already (True) or free for one (False); else refused."""
        if path.exists() and not path.is_dir():
            raise OutputError(f"--out {path}: it is a file, not a folder for a sweep's store")
        if not (path.is_dir() and any(path.iterdir())):
            return False
        try:
            ok = json.loads((path / MANIFEST).read_text()).get("store") == SIGNATURE
        except (OSError, ValueError, AttributeError):
            ok = False
        if not ok:
            raise OutputError(
                f"--out {path}: the folder is not empty and not a varigain sweep store "
                f"(no {MANIFEST} written by varigain sweep); varigain does not write into "
                "folders it did not make: choose another --out"
            )
        return True

    @classmethod
    def open(cls, path: Path, command: str = "", controllers: list[str] | None = None,
             error_unit: str = "m") -> Store:  # fmt: skip
        """The store at ``path``, created if the folder is absent or empty; else refused.

        ``controllers``: the sweep's, in its order, kept in the manifest (after those of the
        store's earlier sweeps) so that the report sets the laws out in the order given.
        ``error_unit``: the unit of the stored errors, the scenario's output's (an arm's: m).
        """
        try:
            if not cls.check(path):
                (path / "rows").mkdir(parents=True, exist_ok=True)
                files.replace(
                    path / MANIFEST,
                    json.dumps(
                        {
                            "store": SIGNATURE,
                            "command": command,
                            "controllers": controllers or [],
                            "error_unit": error_unit,
                        }
                    ),
                )
            else:
                manifest = json.loads((path / MANIFEST).read_text())
                known = list(manifest.get("controllers", []))
                more = [c for c in controllers or [] if c not in known]
                if more:
                    manifest["controllers"] = known + more
                    files.replace(path / MANIFEST, json.dumps(manifest))
        except OSError as exc:
            raise OutputError(f"--out {path}: cannot create the store: "
                              f"{exc.strerror or exc}") from None  # fmt: skip
        (path / "rows").mkdir(exist_ok=True)
        return cls(path)

    def chunks(self) -> list[Path]:
        """The complete chunks, in name order."""
        return sorted((self.path / "rows").glob("*.parquet"))

    def set_aside_damaged(self, progress: Callable[[str], None]) -> list[Path]:
        """Move every chunk that cannot be read whole into ``quarantine/``; returns them.

        A chunk is damaged when it is empty, its contents do not match the hash in its name
        (a flipped bit, a truncation), it fails its page checksums, or it is no chunk of
        varigain's (no ``key`` and ``status`` columns). Its points
        are then not stored, so the next sweep runs them again; nothing is deleted.
        """
        moved = []
        for chunk in self.chunks():
            why = _damage(chunk)
            if not why:
                continue
            folder = self.path / QUARANTINE
            folder.mkdir(exist_ok=True)
            target = folder / chunk.name
            os.rename(chunk, target)
            progress(f"warning: the store's chunk {chunk} {why}; it is set aside as {target} "
                     "and its points run again")  # fmt: skip
            moved.append(target)
        return moved

    def append(self, rows: list[dict[str, Any]]) -> Path:
        """Write ``rows`` as one new chunk, whole; a row's ``"npz"`` (its records) beside it.

        The records go first, so a stored row's records (if it had any) are complete.
        """
        import pyarrow as pa
        import pyarrow.parquet as pq

        for r in rows:
            data, doc = r.pop("npz", None), r.pop("document", None)
            if doc is not None:
                self.write_records(r["key"], doc.encode("utf-8"), ".json")
            if data is not None:
                self.write_records(r["key"], data)
        # by columns: 0.6 ms for a task's 66 rows, against 8.5 ms for Table.from_pylist
        columns = list(dict.fromkeys(k for r in rows for k in r))
        buffer = io.BytesIO()
        pq.write_table(pa.table({k: [r.get(k) for r in rows] for k in columns}), buffer,
                       write_page_checksum=True)  # fmt: skip
        data = buffer.getvalue()
        # named by its own hash, so that any changed byte is found (_damage)
        final = self.path / "rows" / f"{CHUNK}{hashlib.sha256(data).hexdigest()[:32]}.parquet"
        tmp = files.temporary_name(final)
        try:
            files.create(tmp, data)
            os.replace(tmp, final)
        except BaseException as exc:
            with contextlib.suppress(OSError):
                tmp.unlink()
            if isinstance(exc, OSError):
                raise OutputError(f"cannot write to the store: {exc.strerror or exc} "
                                  f"({final.parent}); the points of this task run again "
                                  "next time") from None  # fmt: skip
            raise
        return final

    def table(self, columns: Callable[[str], bool] | None = None) -> Any:
        """Every stored row as one pyarrow Table (chunks may differ in columns: unified).

        ``columns``: read only the columns it accepts (the report reads a few of the ~80).
        """
        import pyarrow as pa
        import pyarrow.parquet as pq

        def read(p: Path) -> Any:
            names = None if columns is None else [c for c in pq.read_schema(p).names
                                                  if columns(c)]  # fmt: skip
            return pq.read_table(p, columns=names, page_checksum_verification=True)

        parts = [read(p) for p in self.chunks()]
        if not parts:
            return pa.table({"key": pa.array([], pa.string())})
        return pa.concat_tables(parts, promote_options="default")

    def frame(self, columns: Callable[[str], bool] | None = None) -> Any:
        """The stored rows as a pandas DataFrame, one per point: an ok row before a failed one.

        ``columns`` as for :meth:`table` (key and status are always read).
        """
        keep = None if columns is None else (lambda c: c in ("key", "status") or columns(c))
        df = self.table(keep).to_pandas()
        if df.empty:
            return df
        df = df.assign(_ok=df["status"] == "ok").sort_values("_ok", kind="stable")
        return df.drop_duplicates("key", keep="last").drop(columns="_ok").reset_index(drop=True)

    def keys(self, include_failed: bool = True) -> set[str]:
        """The identities of the points stored (ok ones, and failed ones if asked)."""
        import pyarrow.parquet as pq

        found: set[str] = set()
        for p in self.chunks():
            t = pq.read_table(p, columns=["key", "status"]).to_pydict()
            found.update(k for k, s in zip(t["key"], t["status"], strict=True)
                         if include_failed or s == "ok")  # fmt: skip
        return found

    def records(self, key: str, suffix: str = ".npz") -> Path:
        """Where the full records of the point ``key`` are kept (``--records``).

        ``suffix``: ".npz" the run, ".json" the scenario document it ran.
        """
        return self.path / "records" / f"{key}{suffix}"

    def write_records(self, key: str, data: bytes, suffix: str = ".npz") -> None:
        """The records of ``key``, written whole (a temporary name, then renamed)."""
        final = self.records(key, suffix)
        try:
            final.parent.mkdir(exist_ok=True)
            files.replace(final, data)
        except OSError as exc:
            raise OutputError(f"cannot write the records of a point to the store: "
                              f"{exc.strerror or exc} ({final.parent})") from None  # fmt: skip

    def read_invalid(self, progress: Callable[[str], None]) -> list[dict[str, Any]]:
        """invalid.json's points; a damaged file is rebuilt empty, with a warning."""
        path = self.path / "invalid.json"
        try:
            doc = json.loads(path.read_text())
        except FileNotFoundError:
            return []
        except (OSError, ValueError):
            doc = None
        if isinstance(doc, list) and all(isinstance(p, dict) and {"values", "controller",
                                          "error"} <= set(p) for p in doc):  # fmt: skip
            return doc
        progress(f"warning: the store's {path} is damaged; it is rebuilt empty (the next sweep "
                 "lists its invalid points again)")  # fmt: skip
        self.write_invalid([])
        return []

    def write_invalid(self, points: list[Any]) -> None:
        """The invalid points of the last run, with their messages (invalid.json)."""
        doc = [{"values": p.values, "controller": p.controller, "error": p.invalid}
               for p in points]  # fmt: skip
        files.replace(self.path / "invalid.json", json.dumps(doc, indent=1))


def _damage(chunk: Path) -> str:
    """What is wrong with a chunk ("" when it reads whole, with its checksums)."""
    import pyarrow.parquet as pq

    try:
        data = chunk.read_bytes()
        if not data:
            return "is empty"
        if chunk.name.startswith(CHUNK) and not chunk.name.endswith(
                f"{hashlib.sha256(data).hexdigest()[:32]}.parquet"):  # fmt: skip
            return "does not match the hash in its name (a changed or truncated file)"
        names = pq.read_schema(chunk).names
        if "key" not in names or "status" not in names:
            return "is not a chunk of varigain's (it has no key and status columns)"
        pq.read_table(chunk, page_checksum_verification=True)
    except Exception as exc:  # any reader failure means a damaged chunk
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return f"cannot be read whole ({first})"
    return ""
