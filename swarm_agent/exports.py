"""Which features an agent must publish for its controllers, and under which key.

A controller's group feature aggregates one *sub-feature* of the agents of one group. In batch
mode the controller asks the agents' runner directly; in distributed mode every agent computes
the sub-features its controller's behaviors use and publishes them in its state message, keyed
by :func:`feature_key`. Both sides derive the list from the library with :func:`exports_for`,
so nothing has to be configured twice.
"""

from __future__ import annotations

import json
from collections.abc import Iterable

from swarm_agent.hfa import HFA, FeatureSpec
from swarm_agent.sha import sha256

__all__ = ["GROUP_FEATURE", "exports_for", "feature_key", "sub_feature"]

GROUP_FEATURE = "Group"
_GROUP_ARGS = ("group", "agg", "feature")


def sub_feature(spec: FeatureSpec) -> FeatureSpec:
    """The subordinates' feature a ``Group`` feature aggregates."""
    args = dict(spec.args)
    name = args.get("feature")
    if not isinstance(name, str):
        raise ValueError(f"group feature {spec.label}: needs a 'feature' argument")
    return FeatureSpec(
        label="_sub",
        name=name,
        kind=spec.kind,
        bind=spec.bind,
        args=tuple((k, v) for k, v in spec.args if k not in _GROUP_ARGS),
    )


def feature_key(spec: FeatureSpec) -> str:
    """A short stable key for a sub-feature (at most 64 characters, wire-safe)."""
    d = spec.to_dict()
    d.pop("label", None)
    digest = sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:12]
    return f"{spec.name[:40]}#{digest}"


def exports_for(hfas: Iterable[HFA], controller_type: str, group: int) -> list[FeatureSpec]:
    """Sub-features that controllers of ``controller_type`` read from members of ``group``."""
    out: dict[str, FeatureSpec] = {}
    for h in hfas:
        if h.agent_type != controller_type:
            continue
        for f in h.features:
            if f.name == GROUP_FEATURE and dict(f.args).get("group") == group:
                sub = sub_feature(f)
                if sub.name != "@behavior":
                    out.setdefault(feature_key(sub), sub)
    return [out[k] for k in sorted(out)]
