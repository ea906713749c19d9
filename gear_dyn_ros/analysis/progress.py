"""A progress bar with rate and ETA (tqdm), shared by sweeps, bag analysis and calibration."""

import sys


class Progress:
    """
    A progress bar with rate and ETA on stderr (tqdm), silent unless ``enabled``.

    Callers enable it only on a terminal (``sys.stderr.isatty()``), so logs and pipes get
    no carriage-return lines; tqdm is imported only then.
    """

    def __init__(self, total, enabled, unit='frequency', desc='sweep'):
        self.total = max(int(total), 1)
        self.enabled = bool(enabled)
        self.done = 0
        self.bar = None
        if self.enabled:
            from tqdm import tqdm
            self.bar = tqdm(total=self.total, desc=desc, unit=unit, file=sys.stderr,
                            dynamic_ncols=True, smoothing=0.1, leave=True)

    def add(self, n):
        """Count ``n`` more done and redraw (tqdm limits the redraw rate)."""
        self.done += n
        if self.bar is not None:
            self.bar.update(n)

    def close(self):
        """End the line."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None
