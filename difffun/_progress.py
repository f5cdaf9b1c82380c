"""The one progress bar of every long job (tune, tune_gains, the crane's tuning,
sweeps): tqdm on stderr."""

from __future__ import annotations

import sys

from tqdm import tqdm

__all__ = ["progress_bar"]


def progress_bar(total: int, desc: str, unit: str, show: bool | None) -> tqdm:
    """A tqdm bar of ``total`` ``unit`` on stderr. ``show``: True always, False never,
    None when stderr is a terminal (so logs and pipes stay clean unless asked)."""
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=True,
                dynamic_ncols=True, disable=None if show is None else not show)
