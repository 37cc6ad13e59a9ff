import sys
from pathlib import Path

import pytest

from pneumri.cli import main


@pytest.fixture
def cli():
    """Run the pneumri CLI in-process; returns the exit code."""
    return lambda *argv: main([str(a) for a in argv])


@pytest.fixture
def repo_root() -> Path:
    return Path(__file__).resolve().parents[2]


@pytest.fixture
def saved_figures(monkeypatch):
    """Every figure saved during the test, by file name (the figure objects themselves)."""
    from matplotlib.figure import Figure

    saved: dict = {}
    original = Figure.savefig

    def keep(self, fname, *args, **kwargs):
        saved[Path(fname).name] = self
        return original(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    return saved
