"""Training progress on the console: a tqdm bar on a terminal, else one line about every 10 %.

Where stdout is not a terminal (``make run > log``, CI) a bar's redraws are no use and tqdm's
output would be one growing line; :class:`Progress` then prints a plain line at each tenth of
the run instead (every iteration for runs of under 10), flushed at once.
"""

from __future__ import annotations

import math
import sys
import time
from typing import TextIO

from tqdm import tqdm

__all__ = ["Progress"]


class Progress:
    """The progress of ``total`` iterations, from ``initial`` (a resumed run).

    Args:
        total (int): the run's iterations (``algo.iterations``).
        initial (int): iterations already done. Defaults to 0.

    Keyword Args:
        enabled (bool): ``progress`` of the config; ``False`` prints nothing. Defaults to True.
        stream (TextIO, optional): where lines go, and whose ``isatty()`` picks the bar or the
            lines. Defaults to ``sys.stdout``.
        fraction (float): the share of ``total`` between two lines. Defaults to 0.1.

    Examples:
        >>> import io
        >>> out = io.StringIO()  # not a terminal: lines
        >>> p = Progress(20, stream=out)
        >>> for k in range(1, 21):
        ...     p.update(k, {"ret": f"{-k:.1f}"})
        >>> p.close()
        >>> len(out.getvalue().splitlines()), out.getvalue().splitlines()[0][:37]
        (10, 'train: iteration 2/20 (10 %) ret=-2.0')
    """

    def __init__(self, total: int, initial: int = 0, *, enabled: bool = True,
                 stream: TextIO | None = None, fraction: float = 0.1):
        self.total, self.enabled = int(total), bool(enabled)
        self.stream = sys.stdout if stream is None else stream
        self.every = max(1, math.ceil(self.total * fraction))
        isatty = getattr(self.stream, "isatty", None)
        self.interactive = bool(isatty and isatty())
        self.bar = None
        if self.enabled and self.interactive:
            self.bar = tqdm(total=self.total, initial=initial, dynamic_ncols=True,
                            file=self.stream)
        self.t0, self.initial = time.perf_counter(), int(initial)

    def update(self, iteration: int, postfix: dict[str, str]) -> None:
        """Iteration ``iteration`` (1-based: the count done) is done; ``postfix``: its figures."""
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix(postfix)
            return
        if iteration % self.every and iteration != self.total:
            return
        elapsed = time.perf_counter() - self.t0
        pct = 100 * iteration / max(self.total, 1)
        figures = " ".join(f"{k}={v}" for k, v in postfix.items())
        print(f"train: iteration {iteration}/{self.total} ({pct:.0f} %) {figures} "
              f"[{elapsed:.0f} s]", file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
