"""The per-iteration progress lines the optimisers print."""

import sys

__all__ = ["Progress"]


class Progress:
    """Per-iteration line on stdout; verbose False/0 silences it, an integer k prints every k-th iteration."""

    def __init__(self, verbose, method, stream=None):
        self.every = int(verbose)
        self.method = method
        self.stream = stream or sys.stdout
        self.header_done = False

    def line(self, k, inner, nfev, f, gmax, kkt, force=False):
        if self.every <= 0 or not (force or k % self.every == 0):
            return
        if not self.header_done:
            print(f"{self.method}:  iter  inner   nfev        objective   max(g)       KKT", file=self.stream)
            self.header_done = True
        print(
            f"{self.method}: {k:5d} {inner:6d} {nfev:6d}  {f:15.8e}  {gmax:10.3e}  {kkt:9.3e}",
            file=self.stream,
            flush=True,
        )

    def done(self, message):
        if self.every > 0:
            print(f"{self.method}: {message}", file=self.stream, flush=True)
