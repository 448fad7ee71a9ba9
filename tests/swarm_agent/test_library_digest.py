"""``Library.digest``: equal for the same behaviors, different when any version differs."""

from __future__ import annotations

from pathlib import Path

from controller_host.controllers import controller_library
from swarm_cli.mining_batch import DEFAULT_LIBRARY, load_library


def test_digest_is_a_function_of_the_stored_behaviors(tmp_path: Path) -> None:
    a, b = load_library(DEFAULT_LIBRARY), load_library(DEFAULT_LIBRARY)
    assert a.digest() == b.digest() and len(a.digest()) == 64
    c = controller_library(tmp_path / "copy")
    for name in a.names():
        for e in a.versions(name):
            c.add_entry(e)
    assert c.digest() == a.digest()
    hfa = next(h for n in a.names() if (h := a.get_hfa(n)) is not None)
    doc = hfa.to_dict()
    doc["name"] = f"{doc['name']}Copy"
    c.put(doc, kind="hfa")  # one more behavior
    assert c.digest() != a.digest()
