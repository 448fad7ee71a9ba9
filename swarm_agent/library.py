"""The behavior library: named, versioned, content-hashed behavior documents.

Entries are immutable: saving a behavior again creates the next version. Each document kind has
its own validator (``hfa`` is built in; controllers add ``joint``). On disk a library is a
folder of ``<name>.v<version>.json`` files, each written atomically (write, fsync, rename), so a
crash never leaves a half-written behavior and a restarted host rebuilds from the folder.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm_agent.errors import EngineError, HFAError
from swarm_agent.hfa import HFA, validate_behavior_name
from swarm_agent.wire.codec import canonical_hash as content_hash

__all__ = [
    "Library",
    "LibraryEntry",
    "LibraryError",
    "atomic_write",
    "content_hash",
]

log = logging.getLogger(__name__)

# broader than a behavior name on purpose: a file an older version saved under a name the rule
# now refuses is seen, skipped and reported, not silently ignored
_FILE = re.compile(r"^(?P<name>[A-Za-z_@][A-Za-z0-9_.:-]{0,63})\.v(?P<version>\d{1,9})\.json$")
MAX_DOC_BYTES = 16 * 1024 * 1024


class LibraryError(EngineError):
    """A library document or file is invalid."""


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old file or the new one, never half."""
    import tempfile  # here, not at the top: a robot process never writes (tempfile pulls in
    # shutil, bz2, lzma and random, ~0.5 MiB it would carry for nothing)

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


@dataclass(frozen=True, slots=True)
class LibraryEntry:
    """One version of one behavior document."""

    name: str
    version: int
    kind: str
    doc: Mapping[str, Any]
    sha256: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "version": self.version,
            "kind": self.kind,
            "sha256": self.sha256,
            "doc": dict(self.doc),
        }


Validator = Callable[[Mapping[str, Any]], Any]


class Library:
    """Behaviors by name and version, optionally backed by a folder.

    Args:
        root: folder to load from and save to (None: in memory only).
        validators: extra document kinds and how to validate them (``kind -> fn(doc)``).
        keep: most versions kept per name by :meth:`add_entry` (None: all). A robot's copy of
            the library is fed from the network, so it keeps only the newest few.
    """

    def __init__(
        self,
        root: str | Path | None = None,
        *,
        validators: Mapping[str, Validator] | None = None,
        keep: int | None = None,
    ) -> None:
        self.root = None if root is None else Path(root)
        self.keep = keep
        self._validators: dict[str, Validator] = {"hfa": HFA.from_dict}
        self._validators.update(validators or {})
        self._entries: dict[str, list[LibraryEntry]] = {}
        self._hfa_cache: dict[tuple[str, int], HFA] = {}
        self.listeners: list[Callable[[LibraryEntry], None]] = []
        #: files the last :meth:`load` skipped, each ``"<file>: <why>"`` (also logged)
        self.problems: list[str] = []
        if self.root is not None and self.root.exists():
            self.load()

    # -- reading ------------------------------------------------------------------------------
    def names(self) -> list[str]:
        """Every behavior name, sorted."""
        return sorted(self._entries)

    def entries(self) -> Iterable[LibraryEntry]:
        """The newest version of every behavior."""
        for name in self.names():
            yield self._entries[name][-1]

    def entry(self, name: str, version: int | None = None) -> LibraryEntry | None:
        """One entry (newest version unless ``version`` is given), or None."""
        vs = self._entries.get(name)
        if not vs:
            return None
        if version is None:
            return vs[-1]
        for e in vs:
            if e.version == version:
                return e
        return None

    def versions(self, name: str) -> list[LibraryEntry]:
        """Every stored version of ``name``, oldest first ([] if unknown)."""
        return list(self._entries.get(name, ()))

    def get_hfa(self, name: str, version: int | None = None) -> HFA | None:
        """The HFA called ``name`` (newest version unless given), or None."""
        e = self.entry(name, version)
        if e is None or e.kind != "hfa":
            return None
        key = (e.name, e.version)
        if key not in self._hfa_cache:
            self._hfa_cache[key] = HFA.from_dict(e.doc)
        return self._hfa_cache[key]

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def digest(self) -> str:
        """sha256 over every stored version's name, number and document hash: two libraries
        with the same digest hold the same behaviors (results made with one stand for the
        other)."""
        h = hashlib.sha256()
        for name in self.names():
            for e in self._entries[name]:
                h.update(f"{e.name}\t{e.version}\t{e.sha256}\n".encode())
        return h.hexdigest()

    # -- writing ------------------------------------------------------------------------------
    def put(self, item: HFA | Mapping[str, Any], *, kind: str | None = None) -> LibraryEntry:
        """Add a new version of a behavior (an HFA, or a document of a registered kind)."""
        if isinstance(item, HFA):
            doc, kind = item.to_dict(), "hfa"
        else:
            if kind is None:
                raise LibraryError("put: a plain document needs its kind")
            doc = dict(item)
        name = self._validate(kind, doc)
        digest = content_hash(doc)
        vs = self._entries.setdefault(name, [])
        if vs and vs[-1].sha256 == digest and vs[-1].kind == kind:
            return vs[-1]  # saving the same content twice is not a new version
        entry = LibraryEntry(name, (vs[-1].version + 1) if vs else 1, kind, doc, digest)
        if self.root is not None:
            self._write(entry)
        vs.append(entry)
        for cb in self.listeners:
            cb(entry)
        return entry

    def add_entry(self, entry: LibraryEntry) -> bool:
        """Add an entry received from elsewhere (verified); False if already known."""
        if content_hash(entry.doc) != entry.sha256:
            raise LibraryError(f"{entry.name} v{entry.version}: sha256 does not match the doc")
        name = self._validate(entry.kind, entry.doc)
        if name != entry.name:
            raise LibraryError(f"entry name {entry.name!r} differs from its doc's {name!r}")
        vs = self._entries.setdefault(name, [])
        if any(e.version == entry.version for e in vs):
            return False
        vs.append(entry)
        vs.sort(key=lambda e: e.version)
        if self.keep is not None and len(vs) > self.keep:
            for old in vs[: len(vs) - self.keep]:
                self._hfa_cache.pop((old.name, old.version), None)
            del vs[: len(vs) - self.keep]
        if self.root is not None:
            self._write(entry)
        for cb in self.listeners:
            cb(entry)
        return True

    def discard(self, name: str, drop: Callable[[LibraryEntry], bool]) -> list[LibraryEntry]:
        """Forget the versions of ``name`` for which ``drop`` is true (in memory only: files on
        disk are untouched). A robot uses it to drop a version its host never issued; returns
        the dropped entries."""
        vs = self._entries.get(name, [])
        gone = [e for e in vs if drop(e)]
        if gone:
            for e in gone:
                self._hfa_cache.pop((e.name, e.version), None)
            rest = [e for e in vs if not drop(e)]
            if rest:
                self._entries[name] = rest
            else:
                del self._entries[name]
        return gone

    def _validate(self, kind: str, doc: Mapping[str, Any]) -> str:
        fn = self._validators.get(kind)
        if fn is None:
            raise LibraryError(
                f"unknown document kind {kind!r} (known: {sorted(self._validators)})"
            )
        try:
            fn(doc)
        except (ValueError, TypeError) as e:
            raise LibraryError(f"invalid {kind} document: {e}") from None
        name = doc.get("name")
        if not isinstance(name, str):
            raise LibraryError(f"{kind} document has no name")
        try:  # every kind: the name becomes a key chunk and a Command.behavior
            validate_behavior_name(name, f"{kind} name")
        except HFAError as e:
            raise LibraryError(str(e)) from None
        return name

    def _write(self, e: LibraryEntry) -> None:
        assert self.root is not None
        body = {"kind": e.kind, "version": e.version, "sha256": e.sha256, "doc": dict(e.doc)}
        text = json.dumps(body, sort_keys=True, indent=1, allow_nan=False)
        atomic_write(self.root / f"{e.name}.v{e.version}.json", text.encode("utf-8"))

    def load(self) -> list[str]:
        """(Re)load every entry from the folder; returns problems found (bad files are skipped)."""
        assert self.root is not None
        problems: list[str] = []
        for path in sorted(self.root.iterdir()):
            m = _FILE.match(path.name)
            if not m:
                continue
            try:
                if path.stat().st_size > MAX_DOC_BYTES:
                    raise LibraryError("file too large")
                body = json.loads(path.read_text("utf-8"))
                if not isinstance(body, dict):
                    raise LibraryError("not a JSON object")
                entry = LibraryEntry(
                    m["name"],
                    int(m["version"]),
                    str(body["kind"]),
                    body["doc"],
                    str(body["sha256"]),
                )
                if entry.version != body.get("version"):
                    raise LibraryError("version in file differs from its name")
                if content_hash(entry.doc) != entry.sha256:
                    raise LibraryError("sha256 does not match the doc")
                name = self._validate(entry.kind, entry.doc)
                if name != entry.name:
                    raise LibraryError(f"doc name {name!r} differs from the file name")
            except (OSError, ValueError, KeyError, TypeError) as e:
                problems.append(f"{path.name}: {e}")
                log.warning("library %s: skipped %s: %s", self.root, path.name, e)
                continue
            vs = self._entries.setdefault(entry.name, [])
            if not any(x.version == entry.version for x in vs):
                vs.append(entry)
                vs.sort(key=lambda x: x.version)
        self.problems = problems
        return problems
