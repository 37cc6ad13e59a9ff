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
