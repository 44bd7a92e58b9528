"""The benchmark's progress line: a bar, success so far, elapsed time and time left.

The time left is estimated per policy, because policies differ in episode length (a VLM
policy waiting on its rate limit takes several times RANDOM's time): the remaining episodes
of each policy times that policy's mean episode time so far, over the cells that run side by
side, scaled by how much wall time the run has spent per episode-second (resets, starts and
the cells' contention for cores). A policy with no finished episode yet counts at the mean of
all finished ones.
"""

from __future__ import annotations

import sys
import time
from collections import Counter, defaultdict
from collections.abc import Callable, Iterable


def hms(seconds: float) -> str:
    """`1h02m` or `3m07s`; `?` for NaN."""
    if seconds != seconds:  # NaN
        return "?"
    s = int(seconds)
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


class Progress:
    """One line per finished episode.

    Args:
        total: episodes the run wants, finished before or not.
        done: episodes already recorded before this run.
        todo: the policy of every episode still to run.
        cells: cells running episodes side by side.
        out: where the lines go.
        clock: monotonic time [s].
    """

    def __init__(
        self,
        total: int,
        done: int,
        todo: Iterable[str],
        cells: int = 1,
        out=sys.stdout,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.total, self.done, self.out, self.clock = total, done, out, clock
        self.t0 = clock()
        self.cells = max(1, cells)
        self.left: Counter[str] = Counter(todo)
        self.episode_s: defaultdict[str, list[float]] = defaultdict(list)
        self.ran = self.ok = self.errors = 0

    def time_left_s(self, elapsed_s: float) -> float:
        """Estimated wall time [s] of the episodes not yet run (NaN before the first one)."""
        observed = [t for times in self.episode_s.values() for t in times]
        if not observed or sum(observed) <= 0.0:
            return float("nan")
        overall = sum(observed) / len(observed)
        wall_per_episode_s = elapsed_s * self.cells / sum(observed)
        work = sum(
            n * (sum(self.episode_s[p]) / len(self.episode_s[p]) if self.episode_s[p] else overall)
            for p, n in self.left.items()
        )
        return work * wall_per_episode_s / self.cells

    def episode(
        self,
        text: str,
        success: bool,
        policy: str = "",
        episode_s: float = 0.0,
        error: bool = False,
    ) -> str:
        """Count one finished (or, with `error`, failed and not recorded) episode; its line.

        Args:
            text: what happened, for the line.
            success: the target was picked.
            policy: the episode's policy.
            episode_s: the episode's own wall time [s].
            error: the episode could not be recorded (it stays to do).
        """
        if not error:
            self.done += 1
            self.ran += 1
            self.left[policy] -= 1
            if self.left[policy] <= 0:
                del self.left[policy]
            self.episode_s[policy].append(episode_s)
        self.ok += success
        self.errors += error
        elapsed_s = self.clock() - self.t0
        filled = int(20 * self.done / self.total) if self.total else 20
        bar = "#" * filled + "." * (20 - filled)
        line = (
            f"[{bar}] {self.done}/{self.total} | success {self.ok}/{self.ran} this run"
            + (f" | {self.errors} errors" if self.errors else "")
            + f" | {hms(elapsed_s)} elapsed, ~{hms(self.time_left_s(elapsed_s))} left | {text}"
        )
        print(line, file=self.out, flush=True)
        return line

    def note(self, text: str) -> None:
        print(f"[bench] {text}", file=self.out, flush=True)
