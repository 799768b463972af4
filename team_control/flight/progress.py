"""A flight's progress, from /team/flight_status: a bar on a terminal, else 10 % lines."""

from __future__ import annotations

from dataclasses import dataclass, field
import sys
from typing import Any, TextIO


@dataclass
class Progress:
    """Shows the steps flown (see the module docstring)."""

    steps: int
    out: TextIO = field(default_factory=lambda: sys.stdout)
    bar: Any = None
    shown: int = 0

    def __post_init__(self) -> None:
        """Open the bar when stderr is a terminal."""
        if sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=self.steps, desc='flying', unit='step', leave=False,
                            file=sys.stderr)

    def step(self, k: int) -> None:
        """Show that step ``k`` has been flown."""
        if self.bar is not None:
            self.bar.update(max(0, k - self.bar.n))
            return
        tenth = max(1, self.steps // 10)
        if k > self.shown and (k // tenth > self.shown // tenth or k == self.steps):
            self.shown = k
            print(f'fly: step {k}/{self.steps} ({100 * k // self.steps} %)', file=self.out,
                  flush=True)

    def close(self) -> None:
        """Close the bar."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None
