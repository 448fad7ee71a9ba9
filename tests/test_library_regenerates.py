"""The committed mining library is exactly what the scripted lessons make.

``swarm train mining --seed 0`` (the trainers, through the training API) must rebuild
``deploy/library/mining`` byte for byte: every fitted tree, sample and episode. This pins three
things at once: nobody edited the library by hand, a change that was meant to leave results
alone did, and the lessons' numbers do not depend on the CPU (numpy's SVML loops on AVX-512
machines once gave other last bits than the C library; swarm_agent/libm.py).
"""

from __future__ import annotations

import filecmp
import os
import subprocess
import sys
from pathlib import Path

from swarm_cli.mining_batch import DEFAULT_LIBRARY


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()}


def test_swarm_train_mining_rebuilds_the_committed_library(tmp_path: Path) -> None:
    out = tmp_path / "mining"
    env = {k: v for k, v in os.environ.items() if k != "NPY_DISABLE_CPU_FEATURES"}
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarm_cli.main",
            "train",
            "mining",
            "--out",
            str(out),
            "--seed",
            "0",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    made, committed = _files(out), _files(DEFAULT_LIBRARY)
    assert made == committed, (sorted(made - committed), sorted(committed - made))
    differ = [
        f for f in sorted(made) if not filecmp.cmp(out / f, DEFAULT_LIBRARY / f, shallow=False)
    ]
    assert differ == [], f"regenerated files differ from deploy/library/mining: {differ}"
