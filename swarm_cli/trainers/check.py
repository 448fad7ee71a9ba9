"""``swarm train mining --check``: replay every trainer beside its learned behavior.

Each lesson's scene is built again on seeds the training never used; the learned HFA from the
library drives the trainee while the trainer's judgement watches, tick by tick. The agreement of
a behavior is the share of ticks where the learned HFA does what the trainer would: switch where
it switches, stay where it keeps going (:func:`swarm_cli.trainers.harness.replay`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from swarm_agent.library import Library
from swarm_cli.trainers.harness import Agreement, Lesson, replay

__all__ = ["CHECK_SEEDS", "THRESHOLD", "agreement_table", "check_lessons", "mining_lessons"]

#: Scene seeds of the check: none of them is a training scene's seed.
CHECK_SEEDS = (9001, 9002, 9003)
#: A behavior agreeing with its trainer on fewer ticks than this fails the check.
THRESHOLD = 0.95


def mining_lessons(lib: Library) -> list[Lesson]:
    """Every lesson of ``swarm train mining`` (baseline, archers, hierarchy), scenes on ``lib``."""
    from swarm_cli.trainers.baseline import BASELINE_LESSONS
    from swarm_cli.trainers.hierarchy import hierarchy_lessons

    return [make(lib) for _, make in BASELINE_LESSONS] + hierarchy_lessons(lib)


def check_lessons(
    lessons: Sequence[Lesson],
    lib: Library,
    *,
    seeds: Sequence[int] = CHECK_SEEDS,
    log: Callable[[str], None] | None = None,
) -> list[Agreement]:
    """Replay each lesson's learned behavior (from ``lib``) on ``seeds``.

    Raises:
        LookupError: a lesson's behavior is not in the library.
    """
    out = []
    for lesson in lessons:
        hfa = lib.get_hfa(lesson.draft.name)
        if hfa is None:
            raise LookupError(f"behavior {lesson.draft.name!r} is not in the library")
        a = replay(lesson, hfa, seeds=seeds)
        if log is not None:
            log(f"{a.name}: {100 * a.agree:.1f}% of {a.ticks} ticks")
        out.append(a)
    return out


def agreement_table(rows: Sequence[Agreement], threshold: float = THRESHOLD) -> str:
    """Markdown: per behavior, ticks, agreement, the trainer's switches and their agreement,
    per-state agreement, and whether it passes."""
    lines = [
        "| behavior | ticks | agreement | trainer switches | at switches | per state | pass |",
        "|---|---:|---:|---:|---:|---|---|",
    ]
    for a in rows:
        states = ", ".join(f"{k} {100 * v:.0f}% ({n})" for k, (n, v) in a.per_state.items())
        ok = "yes" if a.agree >= threshold else "**no**"
        lines.append(
            f"| {a.name} | {a.ticks} | {100 * a.agree:.1f}% | {a.switches} "
            f"| {100 * a.switch_agree:.1f}% | {states} | {ok} |"
        )
    return "\n".join(lines) + "\n"
