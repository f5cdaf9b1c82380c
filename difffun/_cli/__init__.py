"""The ``difffun`` command line: one module per sub-command, each parse → call the
public API → write. ``main`` is the entry point (``difffun`` and ``python -m
difffun``)."""

from .main import main as main
