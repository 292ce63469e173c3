"""The one progress bar of gearjax: tqdm when it is installed (extra `[cli]`), otherwise
nothing, so that long work never needs an optional dependency to run."""

from __future__ import annotations


class _Silent:
    def update(self, n: int = 1):
        pass

    def set_postfix(self, **kw):
        pass

    def close(self):
        pass


def progress_bar(enabled: bool, total: int, desc: str, initial: int = 0):
    """A progress bar over `total` units of work (`update(n)`, `set_postfix(**values)`,
    `close()`): a `tqdm` bar when `enabled` and tqdm is installed, else one that shows
    nothing."""
    if not enabled:
        return _Silent()
    try:
        from tqdm import tqdm
    except ImportError:
        return _Silent()
    return tqdm(total=total, initial=initial, desc=desc, leave=False)


def solver_progress_meter(enabled: bool):
    """The diffrax progress meter of a simulation: `TqdmProgressMeter` when `enabled` and
    tqdm is installed, else `NoProgressMeter`."""
    import diffrax

    if enabled:
        try:
            import tqdm  # noqa: F401

            return diffrax.TqdmProgressMeter(refresh_steps=2000)
        except ImportError:
            pass
    return diffrax.NoProgressMeter()
