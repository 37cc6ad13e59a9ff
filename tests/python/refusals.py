"""The one check of a refused command line, shared by the tests: an input error is
exit 2, one `pneumri: error:` message naming every reason, no traceback, and
nothing written at the output directory."""

from __future__ import annotations

from pathlib import Path

from pneumri.cli import main


def assert_refused(capsys, out: Path, argv, *reason: str) -> str:
    """Runs `pneumri ARGV --out OUT` in-process; returns the error message."""
    code = main([*map(str, argv), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("pneumri: error: ") and "Traceback" not in err
    for r in reason:
        assert r in err, err
    assert not out.exists()
    return err
