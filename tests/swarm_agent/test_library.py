"""The behavior library: versions, content hashes, on-disk reload, corrupted files, add_entry."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from swarm_agent.hfa import HFA, StateSpec
from swarm_agent.library import Library, LibraryEntry, LibraryError, atomic_write, content_hash


def _hfa(name: str = "T", doc: str = "") -> HFA:
    return HFA(name, states=(StateSpec("start"), StateSpec("go", "Move")), doc=doc)


def test_versions_increment_and_identical_content_is_not_a_new_version() -> None:
    lib = Library()
    seen: list[LibraryEntry] = []
    lib.listeners.append(seen.append)
    e1 = lib.put(_hfa(doc="one"))
    e2 = lib.put(_hfa(doc="two"))
    assert (e1.version, e2.version) == (1, 2)
    assert lib.put(_hfa(doc="two")) is e2
    e3 = lib.put(_hfa(doc="one"))  # back to older content: still a new version
    assert e3.version == 3
    assert [e.version for e in seen] == [1, 2, 3]
    assert lib.get_hfa("T") == _hfa(doc="one")
    assert lib.get_hfa("T", 2) == _hfa(doc="two")
    assert lib.get_hfa("T", 9) is None and lib.get_hfa("U") is None
    assert lib.entry("T").version == 3  # type: ignore[union-attr]
    lib.put(_hfa("A"))
    assert lib.names() == ["A", "T"]
    assert [(e.name, e.version) for e in lib.entries()] == [("A", 1), ("T", 3)]
    assert "A" in lib and "B" not in lib


def test_content_hash_is_verified_and_canonical() -> None:
    lib = Library()
    e = lib.put(_hfa())
    assert e.sha256 == content_hash(e.doc) == content_hash(_hfa().to_dict())
    reordered = dict(reversed(list(e.doc.items())))
    assert content_hash(reordered) == e.sha256
    assert content_hash({**e.doc, "doc": "x"}) != e.sha256


def test_on_disk_library_reloads_the_same_entries(tmp_path: Path) -> None:
    lib = Library(tmp_path)
    lib.put(_hfa(doc="one"))
    lib.put(_hfa(doc="two"))
    lib.put(_hfa("Other"))
    files = sorted(p.name for p in tmp_path.iterdir())
    assert files == ["Other.v1.json", "T.v1.json", "T.v2.json"]
    again = Library(tmp_path)
    assert again.names() == lib.names()
    for name in lib.names():
        for v in (1, 2):
            a, b = lib.entry(name, v), again.entry(name, v)
            assert a == b
    assert again.get_hfa("T") == _hfa(doc="two")
    assert again.get_hfa("T", 1) == _hfa(doc="one")
    # Saving the same content after a restart is still not a new version.
    assert again.put(_hfa(doc="two")).version == 2
    assert again.put(_hfa(doc="three")).version == 3
    assert Library(tmp_path).entry("T").version == 3  # type: ignore[union-attr]


def _rewrite(path: Path, fn: Any) -> None:
    body = json.loads(path.read_text())
    fn(body)
    path.write_text(json.dumps(body))


def test_corrupted_files_are_skipped_and_reported(tmp_path: Path) -> None:
    lib = Library(tmp_path)
    for name in ("Good", "Tampered", "Renamed", "Versioned", "Invalid"):
        lib.put(_hfa(name))
    _rewrite(tmp_path / "Tampered.v1.json", lambda b: b["doc"].update(doc="evil"))
    _rewrite(tmp_path / "Versioned.v1.json", lambda b: b.update(version=7))

    def rename(b: dict[str, Any]) -> None:
        b["doc"]["name"] = "Good"
        b["sha256"] = content_hash(b["doc"])

    _rewrite(tmp_path / "Renamed.v1.json", rename)

    def invalidate(b: dict[str, Any]) -> None:
        b["doc"]["states"] = []
        b["sha256"] = content_hash(b["doc"])

    _rewrite(tmp_path / "Invalid.v1.json", invalidate)
    (tmp_path / "Garbage.v1.json").write_bytes(b"\x00{not json")
    (tmp_path / "List.v1.json").write_text("[1, 2]")
    (tmp_path / "Missing.v1.json").write_text('{"kind": "hfa"}')
    (tmp_path / "notes.txt").write_text("ignored: not a library file name")

    fresh = Library(tmp_path)
    problems = fresh.load()
    assert fresh.names() == ["Good"]
    assert fresh.get_hfa("Good") == _hfa("Good")
    bad = sorted(p.split(":")[0] for p in problems)
    assert bad == sorted(
        f"{n}.v1.json"
        for n in ("Tampered", "Renamed", "Versioned", "Invalid", "Garbage", "List", "Missing")
    )
    text = "\n".join(problems)
    assert "sha256" in text and "version" in text and "differs" in text


def test_add_entry_verifies_the_hash_and_the_name(tmp_path: Path) -> None:
    src = Library()
    e = src.put(_hfa())
    dst = Library(tmp_path)
    seen: list[LibraryEntry] = []
    dst.listeners.append(seen.append)
    with pytest.raises(LibraryError, match="sha256"):
        dst.add_entry(replace(e, sha256="0" * 64))
    forged = {**e.doc, "doc": "changed"}
    with pytest.raises(LibraryError, match="sha256"):
        dst.add_entry(replace(e, doc=forged))
    with pytest.raises(LibraryError, match="differs"):
        dst.add_entry(replace(e, name="U"))
    bad = {**e.doc, "states": []}
    with pytest.raises(LibraryError, match="invalid hfa"):
        dst.add_entry(replace(e, doc=bad, sha256=content_hash(bad)))
    assert dst.names() == [] and seen == []
    assert dst.add_entry(e) is True
    assert dst.add_entry(e) is False
    assert seen == [e]
    assert dst.get_hfa("T") == _hfa()
    assert Library(tmp_path).entry("T") == e  # written to disk as well


def test_plain_documents_need_a_known_kind() -> None:
    def joint(d: Any) -> None:
        if "name" not in d:
            raise ValueError("joint: no name")

    lib = Library(validators={"joint": joint})
    with pytest.raises(LibraryError, match="kind"):
        lib.put({"name": "J"})
    with pytest.raises(LibraryError, match="joint"):
        lib.put({"name": "J"}, kind="mystery")
    with pytest.raises(LibraryError, match="invalid joint"):
        lib.put({"nom": "J"}, kind="joint")
    e = lib.put({"name": "J", "groups": [1]}, kind="joint")
    assert e.kind == "joint" and e.version == 1
    assert lib.get_hfa("J") is None  # not an HFA
    with pytest.raises(LibraryError, match="invalid hfa"):
        lib.put({"name": "H"}, kind="hfa")


def test_atomic_write_replaces_whole_files_and_leaves_no_temporaries(tmp_path: Path) -> None:
    p = tmp_path / "sub" / "f.json"
    atomic_write(p, b"first")
    atomic_write(p, b"second")
    assert p.read_bytes() == b"second"
    assert [x.name for x in p.parent.iterdir()] == ["f.json"]


@pytest.mark.parametrize("name", ["Evil:1", "@Evil", "Evil@0/1", "a b", "x" * 65])
def test_a_behavior_name_no_key_chunk_can_carry_is_refused(name: str) -> None:
    doc = {**_hfa().to_dict(), "name": name}
    with pytest.raises(ValueError, match="behavior name"):
        HFA.from_dict(doc)
    with pytest.raises(LibraryError, match="behavior name"):
        Library().put(doc, kind="hfa")


def test_a_library_file_with_such_a_name_is_skipped_counted_and_logged(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    Library(tmp_path).put(_hfa("Good"))
    doc = {**_hfa().to_dict(), "name": "Evil:1"}  # saved by a version before the rule
    body = {"kind": "hfa", "version": 1, "sha256": content_hash(doc), "doc": doc}
    (tmp_path / "Evil:1.v1.json").write_text(json.dumps(body))
    with caplog.at_level("WARNING", logger="swarm_agent.library"):
        lib = Library(tmp_path)
    assert lib.names() == ["Good"]
    assert len(lib.problems) == 1 and lib.problems[0].startswith("Evil:1.v1.json:")
    assert "behavior name" in lib.problems[0]
    assert any("Evil:1.v1.json" in r.getMessage() for r in caplog.records)
