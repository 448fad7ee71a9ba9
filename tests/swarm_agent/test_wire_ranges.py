"""Every numeric field's documented range (docs/protocol.md, "Ranges of every numeric field")
is what its decoder enforces, and every list is capped (issue 16 items 16 and the Deliver list).

The table is read from the document, so a range that is documented but not checked (or checked
differently) fails here.
"""

from __future__ import annotations

import copy
import math
import re
from pathlib import Path
from typing import Any

import pytest

from swarm_agent.wire import messages as M
from swarm_agent.wire.codec import PROTOCOL_VERSION, DecodeError, Message, packb

DOC = Path(__file__).resolve().parents[2] / "docs" / "protocol.md"
NODE = {
    "type": "Squad",
    "path": "0",
    "groups": [
        {
            "index": 0,
            "of": "infantry",
            "kind": "agent",
            "min": 0,
            "pref": 1,
            "max": None,
            "members": ["a1"],
        },
    ],
}

VALID: dict[str, Message] = {
    "AgentState": M.AgentState("a1", "infantry", 5, 1.0, ("X",), {}, {"f": 1.0}, (1.0, 2.0, 0.5)),
    "Command": M.Command(
        3, "Wander", {"t": {"kind": "ground", "name": "X", "n": 1}}, "host", 1.0, 2.0
    ),
    "Role": M.Role("a1", "infantry", 1, "0", 0, 0, "Squad@0"),
    "HierarchySnapshot": M.HierarchySnapshot(
        1, NODE, {"infantry": 1}, {"infantry": 0}, {"X": (2, "0" * 64)}
    ),
    "LibraryEntry": M.LibraryEntry.create("X", 1, "hfa", {"name": "X"}),
    "ControllerState": M.ControllerState("Squad@0", "Squad", 1, 1.0),
    "Sensors": M.Sensors(
        "a1",
        "infantry",
        1,
        (1.0, 2.0, 0.0),
        (0.0, 0.0),
        1.0,
        1.0,
        False,
        (("infantry", "a2", 1.0, 1.0, 1.4),),
        {"carrying": 0.0},
    ),
    "Actuate": M.Actuate("a1", 1, (0.0, 0.0)),
    "Clock": M.Clock(1, 0.1, "realtime", 0.1),
    "HostTick": M.HostTick(1, 1.0, {"a1": 4}),
    "Snapshot": M.Snapshot(
        1,
        0.1,
        ("a1",),
        ("infantry",),
        (1.0,),
        (1.0,),
        (0.0,),
        (1.0,),
        (("d1", 1.0, 1.0, 5.0),),
        (1.0,),
        (0,),
        (False,),
        (0.0,),
        100.0,
    ),
    "TrainEvent": M.TrainEvent("s1", 0, "sample", 1.0, {}),
}


def _bound(text: str) -> float:
    text = text.strip()
    neg = text.startswith("-")
    text = text.lstrip("-")
    m = re.fullmatch(r"2\^(\d+)(-1)?", text)
    if m:
        v: float = 2 ** int(m[1]) - (1 if m[2] else 0)
    elif re.fullmatch(r"[A-Z_]+", text):
        v = getattr(M, text)
    else:
        v = float(text) if any(c in text for c in ".e") else int(text)
    return -v if neg else v


def _table() -> list[tuple[str, str, str, float, float, str, bool]]:
    rows = []
    for line in DOC.read_text("utf-8").splitlines():
        m = re.fullmatch(r"\| (\w+) \| ([\w\[\]{}.]+) \| ([\[(])(.+?), (.+?)([\])])(.*)\|", line)
        if m and m[1] in VALID:
            rows.append((m[1], m[2], m[3], _bound(m[4]), _bound(m[5]), m[6], "null" in m[7]))
    return rows


TABLE = _table()


def test_the_table_covers_every_message_with_numbers() -> None:
    assert len(TABLE) >= 50
    assert {r[0] for r in TABLE} == set(VALID)


def _set(obj: Any, path: str, value: Any) -> int:
    """Set every place ``path`` names in ``obj`` to ``value``; returns how many."""
    head, _, rest = path.partition(".")
    m = re.fullmatch(r"(\w+)((?:\[\d*\]|\{\})*)", head)
    assert m, path
    name, subs = m[1], re.findall(r"\[\d*\]|\{\}", m[2])
    targets: list[tuple[Any, Any]] = [(obj, name)]
    for s in subs:
        nxt = []
        for o, k in targets:
            c = o[k]
            if s == "{}":
                nxt += [(c, kk) for kk in c]
            elif s == "[]":
                nxt += [(c, i) for i in range(len(c))]
            else:
                nxt.append((c, int(s[1:-1])))
        targets = nxt
    n = 0
    for o, k in targets:
        if rest:
            n += _set(o[k], rest, value)
        else:
            o[k] = value
            n += 1
    return n


def _payload(msg_name: str, path: str, value: Any) -> bytes:
    m = copy.deepcopy(VALID[msg_name].to_map())
    assert _set(m, path, value) >= 1, (msg_name, path)
    return packb({"v": PROTOCOL_VERSION, "t": type(VALID[msg_name]).TAG, **m})


def _past(v: float, up: bool, is_int: bool) -> float:
    if is_int:
        return int(v) + (1 if up else -1)
    step = max(abs(v) * 1e-6, 1.0)
    return v + step if up else v - step


@pytest.mark.parametrize(("msg", "path", "lo_b", "lo", "hi", "hi_b", "null"), TABLE)
def test_decoder_enforces_the_documented_range(
    msg: str, path: str, lo_b: str, lo: float, hi: float, hi_b: str, null: bool
) -> None:
    cls = type(VALID[msg])
    is_int = isinstance(lo, int) and isinstance(hi, int) and not math.isinf(hi)
    conv = int if is_int else float
    # both bounds are accepted (the lower one unless the interval is open there)
    if lo_b == "[":
        cls.from_wire(_payload(msg, path, conv(lo)))
    else:
        with pytest.raises(DecodeError):
            cls.from_wire(_payload(msg, path, conv(lo)))
    if hi_b == "]":
        cls.from_wire(_payload(msg, path, conv(hi)))
    # just past either end is a reject naming the field
    for v in (_past(lo, False, is_int), _past(hi, True, is_int)):
        with pytest.raises(DecodeError) as exc:
            cls.from_wire(_payload(msg, path, v))
        assert exc.value.reason == "invalid"
    if null:
        cls.from_wire(_payload(msg, path, None))


def _tree(groups: int, per_group: int, prefix: str = "a") -> dict[str, Any]:
    gs = []
    for g in range(groups):
        mem = [f"{prefix}{g}-{j}" for j in range(per_group)]
        gs.append(
            {
                "index": g,
                "of": "infantry",
                "kind": "agent",
                "min": 0,
                "pref": 1,
                "max": None,
                "members": mem,
            }
        )
    return {"type": "Squad", "path": "0", "groups": gs}


def test_hierarchy_member_lists_are_capped_across_the_whole_tree() -> None:
    # 64 groups of 300 ids: each list is small, the tree holds 19,200 agents (> MAX_MEMBERS)
    big = M.HierarchySnapshot(1, None).to_map()
    big["root"] = _tree(64, 300)
    data = packb({"v": 1, "t": "hierarchy", **big})
    with pytest.raises(DecodeError, match="more than 16384 agents"):
        M.HierarchySnapshot.from_wire(data)
    ok = M.HierarchySnapshot(1, _tree(64, M.MAX_MEMBERS // 64))
    assert M.HierarchySnapshot.from_wire(ok.to_wire()).root is not None


def test_an_agent_placed_twice_is_rejected() -> None:
    root = _tree(2, 2)
    root["groups"][1]["members"][0] = root["groups"][0]["members"][0]
    with pytest.raises(DecodeError, match="placed twice"):
        M.HierarchySnapshot.from_wire(
            packb(
                {
                    "v": 1,
                    "t": "hierarchy",
                    "version": 1,
                    "root": root,
                    "allocated": {},
                    "unallocated": {},
                    "library": {},
                }
            )
        )


def test_command_ttl_is_bounded() -> None:
    """A forged command with ttl = 1e9 would keep a robot out of safe mode for 31 years."""
    with pytest.raises(DecodeError, match="ttl"):
        M.Command.from_wire(_payload("Command", "ttl", 1e9))
    assert M.Command.from_wire(_payload("Command", "ttl", 3600.0)).ttl == 3600.0
