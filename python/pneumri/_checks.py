"""Range checks of the CLI's number flags, and text files read with a clear error.

Every limit here is listed, with its reason, in docs/limits.md.  A check raises
`InputError` naming the flag, the value given and the allowed range, so the CLI
exits 2 before any work starts.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

from pneumri.errors import InputError

#: --hold-s: hold after a CSV profile's last row [s]; 10 min is ~9x the paper's 67 s
#: protocol and keeps a 500 Hz trace under ~300 000 rows
HOLD_S_MAX = 600.0
#: run --duration-s: one real-time session [s]
RUN_DURATION_S_MAX = 3600.0
#: step-response / line-response --duration-s [s]: the slowest line (~10 m) settles in < 1 s
RESPONSE_DURATION_S_MAX = 60.0
#: step-response --dt-s [s]: bounds below by the plant's 10 kHz substep scale
DT_S_MIN = 1e-6
#: samples of one step response (8 MB per array)
RESPONSE_SAMPLES_MAX = 1_000_000
#: line-response --cells: the rig file's own limit on line.cells
CELLS_MAX = 10_000
#: line-response geometry: MRI rig lines are 3-10 m of 1-6 mm tube
LINE_LENGTH_M_MAX = 100.0
LINE_DIAMETER_MM = (0.1, 50.0)
MEAN_PRESSURE_KPA_ABS = (1.0, 10_000.0)
END_VOLUME_CM3_MAX = 10_000.0
STEP_KPA_MAX = 10_000.0
#: work of the distributed line, cells x time steps: ~3e7 per second of CPU here, so
#: 3e8 is ~10 s; the default 40 cells at 10 kHz for 60 s is 2.4e7
LINE_CELL_STEPS_MAX = 3e8
#: sweep --n (--random): each rig is one full simulation per controller; 10^6 rigs is a cluster sweep (docs/sweeps.md)
SWEEP_RANDOM_MAX = 1_000_000
SEED_MAX = 2**63 - 1
#: --fault T_S: plant time of a fault [s]
FAULT_T_S_MAX = RUN_DURATION_S_MAX


def finite(flag: str, value: float, lo: float | None = None, hi: float | None = None, *,
           lo_open: bool = False, unit: str = "") -> float:
    """`value` finite and within [lo, hi] (lo excluded with `lo_open`)."""
    u = f" {unit}" if unit else ""
    lo_txt = "" if lo is None else (f"> {lo:g}{u}" if lo_open else f">= {lo:g}{u}")
    hi_txt = "" if hi is None else f"<= {hi:g}{u}"
    allowed = "a finite number" + (f" {lo_txt}" if lo_txt else "") + (" and " if lo_txt and hi_txt else " " if hi_txt else "") + hi_txt
    if not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{flag}: got {value}; allowed: {allowed.strip()}")
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise InputError(f"{flag}: got {value:g}; allowed: {allowed.strip()}")
    if hi is not None and value > hi:
        raise InputError(f"{flag}: got {value:g}; allowed: {allowed.strip()}")
    return float(value)


def integer(flag: str, value: int, lo: int, hi: int) -> int:
    if not (lo <= value <= hi):
        raise InputError(f"{flag}: got {value}; allowed: an integer in [{lo}, {hi}]")
    return int(value)


def read_text(path: str | os.PathLike, what: str, kind: str = "text") -> str:
    """The UTF-8 text of `path`; a missing, unreadable, binary or non-UTF-8 file
    is an `InputError` naming `what` and the path."""
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{what}: got {str(path)!r}, which is a directory; allowed: a {kind} file", field=what)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{what}: got {str(path)!r}, which does not exist; allowed: an existing {kind} file", field=what) from None
    except OSError as exc:
        raise InputError(f"{what}: got {str(path)!r}, which cannot be read ({exc.strerror}); allowed: a readable {kind} file", field=what) from None
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        raise InputError(f"{what}: got {str(path)!r}, UTF-16 text; allowed: a UTF-8 {kind} file (re-save it as UTF-8)", field=what)
    if b"\x00" in data:
        raise InputError(f"{what}: got {str(path)!r}, a binary file (it contains NUL bytes); allowed: a UTF-8 {kind} file", field=what)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise InputError(f"{what}: got {str(path)!r}, which is not UTF-8 text (byte 0x{data[exc.start]:02x} on line {line}); "
                         f"allowed: a UTF-8 {kind} file (re-save it as UTF-8)", field=what) from None


_HOST = re.compile(r"^(?:[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?)(?:\.[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*$")


def address(flag: str, text: str, allow_port_zero: bool = False) -> str:
    """HOST:PORT with an IPv4 address or host name and a port in 1..65535 (0 too
    for a server that may pick a free port)."""
    lo = 0 if allow_port_zero else 1
    allowed = f"HOST:PORT, e.g. 127.0.0.1:47600 (port {lo}-65535)"
    host, sep, port = str(text).rpartition(":")
    if not sep or not host or not port.isdigit() or len(port) > 5 or not (lo <= int(port) <= 65535) or not _HOST.match(host):
        raise InputError(f"{flag}: got {text!r}; allowed: {allowed}")
    return text


def csv_rows_match_header(text: str, what: str) -> None:
    """Every data row of a CSV text has as many fields as its header (blank and
    ``#`` comment lines aside); a longer or shorter row names its line."""
    import csv
    import io

    header_fields = None
    for lineno, row in enumerate(csv.reader(io.StringIO(text)), start=1):
        if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
            continue
        if header_fields is None:
            header_fields = len(row)
            continue
        if len(row) != header_fields:
            raise InputError(f"{what} line {lineno}: got {len(row)} fields ({','.join(row)!r}); allowed: {header_fields} fields, one per header column")


def from_file(exc: Exception, what: str, path: str | None, allowed: str) -> InputError:
    """The core's error about the content of a file, with the file named and,
    where the core's message does not say it (a TOML syntax error, a missing
    key), what is allowed."""
    msg = str(exc)
    if "allowed" not in msg:
        msg += f"; allowed: {allowed}"
    field = getattr(exc, "field", None)
    if path is not None and str(path) not in msg:
        msg, field = f"{what} {path}: {msg}", what
    elif path is not None and msg.startswith(what):
        field = what
    return InputError(msg, field=field)
