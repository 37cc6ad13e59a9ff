"""Outputs that never destroy anything pneumri did not create.

Every file pneumri writes goes through this module (see docs/outputs.md):

- `atomic_output_dir(path)` for an output directory (`--out` of simulate,
  compare, sweep, step-response, line-response, mri report);
- `atomic_output_file(path)` for a single file (force fit/calibrate/convert
  `--out`, log export `--out`, run `--log`).

The rules:

- A target that exists is refused unless ``overwrite`` is set: a non-empty
  directory, the working directory or one of its parents, or a file.  An
  empty path, ``/``, a path under ``/proc``, ``/sys`` or ``/dev`` and a path
  below a file are always refused.  The message names the flag, the path and why.
- A new directory is built as a temporary sibling and renamed into place
  whole.  Into an existing directory (an empty one, or with ``overwrite``)
  each file is written as a temporary and renamed over its final name; a file
  already there is replaced only when pneumri's manifest (`MANIFEST_NAME`, a
  JSON list of the files pneumri wrote and their SHA-256) says pneumri wrote
  it and its content is unchanged since.  Anything else -- a user's file, a
  file the user edited -- is left alone and the whole write is refused before
  a single file is replaced.
- Every file is fsync'ed before its rename.  On any failure, and on
  SIGTERM/SIGHUP/SIGINT while the output is written, the temporaries and any
  parent directories this call created are removed.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import signal
import tempfile
import threading
from pathlib import Path
from typing import Iterator

from pneumri.errors import InputError

#: the file in every output directory that lists what pneumri wrote there
MANIFEST_NAME = ".pneumri-manifest.json"
MANIFEST_FORMAT = "pneumri-output-manifest"

#: pseudo filesystems of the kernel: writing there is never an output
_KERNEL_TREES = (Path("/proc"), Path("/sys"), Path("/dev"))

_OVERWRITE_HINT = "pass --overwrite to replace pneumri's own earlier output"


class Terminated(SystemExit):
    """SIGTERM/SIGHUP arrived while an output was being written (exit 128 + signal)."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some filesystems cannot sync a directory; the files themselves are synced
    finally:
        os.close(fd)


def _is_within(path: Path, root: Path) -> bool:
    return path == root or root in path.parents


def _check_common(path: str | os.PathLike, what: str, kind: str) -> Path:
    """The checks shared by directories and files; returns the absolute target."""
    text = os.fspath(path)
    if not str(text).strip():
        raise InputError(f"{what}: got {text!r}; allowed: a {kind} path (an empty path would mean the working directory)")
    final = Path(text).expanduser().absolute()
    resolved = final.resolve()
    if resolved == Path(resolved.anchor):
        raise InputError(f"{what}: got {text!r}, the filesystem root; allowed: a new {kind} below it")
    for tree in _KERNEL_TREES:
        if _is_within(resolved, tree):
            raise InputError(f"{what}: got {text!r}, which is under {tree}, a kernel filesystem; allowed: a {kind} on a normal filesystem")
    # the directory written in (an existing output directory itself, else the
    # nearest existing ancestor) must be a directory we may write in
    start = [resolved] if kind == "directory" and resolved.is_dir() else []
    for parent in start + list(resolved.parents):
        if parent.exists():
            if not parent.is_dir():
                raise InputError(f"{what}: got {text!r}, but {str(parent)!r} is a file, so nothing can be created below it; allowed: a {kind} path whose parents are directories")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise InputError(f"{what}: got {text!r}, but the directory {str(parent)!r} is not writable; allowed: a {kind} in a writable directory")
            break
    return resolved


def _read_manifest_doc(directory: Path) -> dict | None:
    try:
        doc = json.loads((directory / MANIFEST_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) and doc.get("format") == MANIFEST_FORMAT else None


def _read_manifest(directory: Path) -> dict[str, str]:
    """{relative path: sha256} of what pneumri wrote into `directory`; empty when
    there is no readable manifest (then nothing there counts as pneumri's)."""
    try:
        doc = json.loads((directory / MANIFEST_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    files = doc.get("files") if isinstance(doc, dict) and doc.get("format") == MANIFEST_FORMAT else None
    if not isinstance(files, dict):
        return {}
    return {str(k): str(v) for k, v in files.items() if isinstance(v, str)}


def _manifest_text(files: dict[str, str]) -> str:
    return json.dumps({"format": MANIFEST_FORMAT, "version": 1,
                       "note": "files pneumri wrote into this directory; `--overwrite` replaces only these, and only while unchanged",
                       "files": dict(sorted(files.items()))}, indent=2) + "\n"


def check_output_dir(path: str | os.PathLike, overwrite: bool = False, what: str = "--out") -> Path:
    """Raises `InputError` unless `path` may become (or receive) an output
    directory under the rules above; returns the absolute path.  Call it before
    expensive work so that a refusal comes first; `atomic_output_dir` checks again."""
    final = _check_common(path, what, "directory")
    text = os.fspath(path)
    if final.exists() and not final.is_dir():
        raise InputError(f"{what}: got {text!r}, which is an existing file; pneumri does not turn a file into a directory; allowed: a new or empty directory")
    if final.is_dir() and not overwrite:
        cwd = Path.cwd().resolve()
        if _is_within(cwd, final):
            raise InputError(f"{what}: got {text!r}, which is the working directory or one of its parents; "
                             f"allowed: a new or empty directory; {_OVERWRITE_HINT} (other files are left alone)")
        entries = sorted(os.listdir(final))
        if entries:
            raise InputError(f"{what}: got {text!r}, an existing directory that is not empty ({len(entries)} entries, e.g. {entries[0]!r}); "
                             f"allowed: a new or empty directory; {_OVERWRITE_HINT} (other files are left alone)")
    if final.is_dir() and not os.access(final, os.W_OK | os.X_OK):
        raise InputError(f"{what}: got {text!r}, a directory that is not writable; allowed: a writable directory")
    return final


def check_output_file(path: str | os.PathLike, overwrite: bool = False, what: str = "--out") -> Path:
    """Raises `InputError` unless `path` may be written as an output file; returns the absolute path."""
    final = _check_common(path, what, "file")
    text = os.fspath(path)
    if final.is_dir():
        raise InputError(f"{what}: got {text!r}, which is a directory; allowed: a file path (e.g. a new file inside that directory)")
    if final.exists() or final.is_symlink():
        if not final.is_file():
            raise InputError(f"{what}: got {text!r}, which is not a regular file; allowed: a regular file path")
        if not overwrite:
            raise InputError(f"{what}: got {text!r}, an existing file; allowed: a new file; pass --overwrite to replace it")
    return final


def _make_parents(directory: Path, what: str, text: str) -> list[Path]:
    """Creates `directory` and its missing parents; returns those created (outermost first)."""
    missing = []
    d = directory
    while not d.exists():
        missing.append(d)
        d = d.parent
    created: list[Path] = []
    try:
        for m in reversed(missing):
            m.mkdir()
            created.append(m)
    except OSError as exc:
        _remove_created(created)
        raise InputError(f"{what}: got {text!r}, but the directory {str(exc.filename or m)!r} cannot be created ({exc.strerror}); allowed: a path in a writable directory") from None
    return created


def _remove_created(created: list[Path]) -> None:
    for d in reversed(created):
        try:
            d.rmdir()
        except OSError:
            pass


_signal_lock = threading.Lock()
_signal_depth = 0
_saved_handlers: dict[int, object] = {}


def _raise_terminated(signum, frame):  # noqa: ARG001
    raise Terminated(128 + signum)


@contextlib.contextmanager
def _signals_raise() -> Iterator[None]:
    """While writing: SIGTERM and SIGHUP raise `Terminated` (SIGINT already
    raises KeyboardInterrupt), so the cleanup below runs instead of the process
    dying with its temporaries on disk.  A no-op outside the main thread."""
    global _signal_depth
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    with _signal_lock:
        if _signal_depth == 0:
            for s in (signal.SIGTERM, signal.SIGHUP):
                old = signal.getsignal(s)
                if old in (signal.SIG_DFL, None):
                    _saved_handlers[s] = old
                    signal.signal(s, _raise_terminated)
        _signal_depth += 1
    try:
        yield
    finally:
        with _signal_lock:
            _signal_depth -= 1
            if _signal_depth == 0:
                for s, old in _saved_handlers.items():
                    signal.signal(s, old if old is not None else signal.SIG_DFL)
                _saved_handlers.clear()


def _files_below(root: Path) -> list[str]:
    out = []
    for dirpath, _dirs, files in os.walk(root):
        for name in files:
            out.append(os.path.relpath(os.path.join(dirpath, name), root))
    return sorted(out)


@contextlib.contextmanager
def atomic_output_dir(path: str | os.PathLike, overwrite: bool = False, what: str = "--out") -> Iterator[Path]:
    """Yields a temporary directory next to `path`; on success its files appear
    in `path` (see the module docstring for what may be replaced).

    On any exception, or SIGTERM/SIGHUP/SIGINT, the temporary directory and the
    parents created for it are removed and `path` is left exactly as it was.
    """
    text = os.fspath(path)
    final = check_output_dir(path, overwrite, what)
    created = _make_parents(final.parent, what, text)
    # a new directory is built next to its place and renamed whole; into an existing
    # one the files are built inside it (same filesystem, so each rename is atomic)
    existing = final.is_dir()
    tmp: Path | None = None
    try:
        with _signals_raise():
            try:
                tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}." if not existing else ".pneumri-",
                                            suffix=".tmp", dir=final if existing else final.parent))
            except OSError as exc:
                raise InputError(f"{what}: got {text!r}, but no directory can be created next to it ({exc.strerror}); allowed: a path in a writable directory") from None
            # mkdtemp makes the directory private (0700); the result gets the usual mode
            os.chmod(tmp, 0o777 & ~_umask())
            yield tmp
            _commit_dir(tmp, final, overwrite, what, text, existing)
    except BaseException:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        _remove_created(created)
        raise


def _commit_dir(tmp: Path, final: Path, overwrite: bool, what: str, text: str, existing: bool) -> None:
    files = {rel: _sha256(tmp / rel) for rel in _files_below(tmp) if rel != MANIFEST_NAME}
    for rel in files:
        _fsync_file(tmp / rel)
    if not existing:
        (tmp / MANIFEST_NAME).write_text(_manifest_text(files), encoding="utf-8")
        _fsync_file(tmp / MANIFEST_NAME)
        for dirpath, _dirs, _files in os.walk(tmp):
            _fsync_dir(Path(dirpath))
        if final.exists() or final.is_symlink():
            raise InputError(f"{what}: got {text!r}, which appeared while pneumri was writing; nothing was written; {_OVERWRITE_HINT}")
        try:
            os.rename(tmp, final)
        except OSError as exc:
            raise InputError(f"{what}: got {text!r}, which cannot be created ({exc.strerror}); nothing was written") from None
        _fsync_dir(final.parent)
        return
    others = [e for e in os.listdir(final) if e != tmp.name]
    if others and not overwrite:
        raise InputError(f"{what}: got {text!r}, an empty directory when pneumri started that now holds {others[0]!r}; "
                         f"nothing was written; {_OVERWRITE_HINT}")
    ours = _read_manifest(final)
    refused = []
    if (final / MANIFEST_NAME).exists() and not ours and _read_manifest_doc(final) is None:
        refused.append(f"{MANIFEST_NAME!r} is not a manifest pneumri wrote")
    for rel in files:
        dest = final / rel
        for parent in Path(rel).parents:
            if parent != Path(".") and (final / parent).exists() and not (final / parent).is_dir():
                refused.append(f"{str(parent)!r} is a file pneumri needs as a directory")
                break
        if dest.is_symlink() or (dest.exists() and not dest.is_file()):
            refused.append(f"{rel!r} is not a regular file")
        elif dest.exists():
            if rel not in ours:
                refused.append(f"{rel!r} was not written by pneumri")
            elif _sha256(dest) != ours[rel]:
                refused.append(f"{rel!r} was changed since pneumri wrote it")
    if refused:
        more = f" (and {len(refused) - 3} more)" if len(refused) > 3 else ""
        raise InputError(f"{what}: got {text!r}; with --overwrite pneumri replaces only its own unchanged earlier output, but "
                         + "; ".join(refused[:3]) + more + "; nothing was written; allowed: a new or empty directory, or move those files away")
    for rel in files:
        dest = final / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp / rel, dest)
    # pneumri's own earlier files that this run did not write again: removed when unchanged
    # (a file the user changed is theirs now: left alone and no longer listed)
    for rel, digest in ours.items():
        if rel in files:
            continue
        dest = final / rel
        if dest.is_file() and not dest.is_symlink() and _sha256(dest) == digest:
            dest.unlink()
            for parent in Path(rel).parents:  # and the sub-directories that held only such files
                if parent == Path("."):
                    break
                try:
                    (final / parent).rmdir()
                except OSError:
                    break
    _write_file_atomically(final / MANIFEST_NAME, _manifest_text(files))
    for d in {(final / rel).parent for rel in files} | {final}:
        _fsync_dir(d)
    shutil.rmtree(tmp, ignore_errors=True)


def _write_file_atomically(path: Path, text: str) -> None:
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(name, 0o666 & ~_umask())
        os.replace(name, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(name)
        raise


@contextlib.contextmanager
def atomic_output_file(path: str | os.PathLike, overwrite: bool = False, what: str = "--out") -> Iterator[Path]:
    """Yields a temporary file path next to `path`; it is fsync'ed and renamed
    to `path` on success.  An existing `path` is refused unless `overwrite`
    (the user named that very file).  On any exception or SIGTERM/SIGHUP/SIGINT
    the temporary and the parents created for it are removed."""
    text = os.fspath(path)
    final = check_output_file(path, overwrite, what)
    created = _make_parents(final.parent, what, text)
    tmp: Path | None = None
    try:
        with _signals_raise():
            try:
                fd, name = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent)
            except OSError as exc:
                raise InputError(f"{what}: got {text!r}, but no file can be created next to it ({exc.strerror}); allowed: a path in a writable directory") from None
            os.close(fd)
            tmp = Path(name)
            os.chmod(tmp, 0o666 & ~_umask())
            yield tmp
            if tmp.exists():
                _fsync_file(tmp)
            else:
                raise RuntimeError(f"{what}: the output {str(tmp)!r} was not written")
            if not overwrite and (final.exists() or final.is_symlink()):
                raise InputError(f"{what}: got {text!r}, which appeared while pneumri was writing; nothing was written; pass --overwrite to replace it")
            check_output_file(final, True, what)
            os.replace(tmp, final)
            tmp = None
            _fsync_dir(final.parent)
    except BaseException:
        if tmp is not None:
            with contextlib.suppress(OSError):
                tmp.unlink()
        _remove_created(created)
        raise


def add_overwrite_flag(parser) -> None:
    """`--overwrite` for a command with outputs (the rules are in docs/outputs.md)."""
    parser.add_argument("--overwrite", action="store_true",
                        help="replace pneumri's own earlier output at the target (files it did not write are never touched)")
