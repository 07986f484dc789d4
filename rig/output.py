"""The commands' output files: one check of an ``--out`` before any work, one atomic
writer for text and one for CSV.

Every command that writes a file named by ``--out`` (track, predict, compensate, frame,
export) refuses it with :func:`check_out` before anything is measured or written (after
the inputs it names are loaded);
every file a command writes (its ``--out``, and the CSV files ``validate`` writes into
its folder) goes through :func:`write_out` or :func:`write_csv`: written to a temporary
file beside it and renamed (:func:`calib.report.replacing`), so a failure or a signal
part-way leaves the previous file whole and no temporary behind; a file that cannot be
written is one DataError naming it. The files a command writes beside or into its output
(track's truth files, validate's result set) are checked by :func:`check_written` and
written as one set by :func:`write_together`; :func:`output_folder` removes the folders a
refused run made.
"""

from __future__ import annotations

import csv
import errno
import os
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path

from calib.errors import DataError
from calib.report import replacing


def same_file(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` name one file (the same path, a link to it, a hard link);
    False when either is missing. By device and inode: ``Path.resolve`` raised
    RuntimeError on a loop of links (Python 3.11)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


#: the longest file or folder name (bytes) when the file system does not say (Linux, macOS)
NAME_MAX = 255


def _stat(path: Path, flag: str, given: str | Path) -> os.stat_result | None:
    """``path``'s status (links followed), None when nothing is there; any other failure
    is one DataError naming ``flag`` and the path as ``given`` (a name too long for the
    file system)."""
    try:
        return path.stat()
    except (FileNotFoundError, NotADirectoryError):
        return None
    except OSError as err:
        raise DataError(f"{flag} {given}: {_unusable(path, err)}") from err


def _unusable(path: Path, err: OSError) -> str:
    """Why ``path`` cannot be used, for a message after its flag and name."""
    if err.errno == errno.ELOOP:
        return "is a loop of symbolic links (it never reaches a file)"
    if err.errno == errno.ENAMETOOLONG:
        longest = max(len(os.fsencode(part)) for part in path.parts)
        if longest > NAME_MAX:
            return f"expected names of at most {NAME_MAX} bytes, got one of {longest}"
        return f"the path is too long ({len(os.fsencode(path))} bytes)"
    return f"cannot use it ({err.strerror or type(err).__name__})"


def _not_regular(st: os.stat_result | None) -> str | None:
    """What a path with status ``st`` is when it is there and is neither a regular file
    nor a folder (``"a named pipe (FIFO)"``), for a refusal; else None. Replacing such a
    node by a regular file (as root, ``--out /dev/null --overwrite``) is never meant."""
    if st is None or stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode):
        return None
    for test, kind in ((stat.S_ISFIFO, "a named pipe (FIFO)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(st.st_mode):
            return kind
    return "a special file"


def check_out(out: str | Path, inputs: Mapping[str, str | Path | None], overwrite: bool, *,
              what: str, beside: tuple[str, ...] = (), new_folder: bool = True) -> None:
    """Refuse an ``--out`` before any work: a DataError naming it when it is empty, names
    a folder (ends in '/', '.' or '..'), holds
    a name longer than the file system allows, is a loop of symbolic links (an input
    that is one, or too long a name, is refused by its flag), is a directory or anything
    else there that is not a regular file (a FIFO, a device: even with ``overwrite``),
    is one of the ``inputs`` (by flag, e.g. ``{"--robot": path}``; None entries are
    skipped; a link to an input counts), one of the files written ``beside`` it (track:
    the truth files), under a file (no folder can be made there), under a missing folder
    (only when not ``new_folder``), or (without ``overwrite``) an existing file. ``what``
    names the file in the message (``"T.csv"``)."""
    path = Path(out)
    if not str(out).strip():
        raise DataError(f"--out: expected the {what} file to write, got an empty path")
    if os.path.basename(os.fspath(out)) in ("", ".", ".."):  # dir/ (pathlib drops the /)
        raise DataError(f"--out {out}: expected a file name, not a folder")
    st = _stat(path, "--out", out)
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise DataError(f"--out {out}: is a directory; give the {what} file to write")
    kind = _not_regular(st)
    if kind is not None:
        raise DataError(f"--out {out}: is {kind}, not a regular file; give the {what} file "
                        "to write")
    if path.name in beside:
        raise DataError(f"--out {out}: {path.name} is written beside {what}; choose another "
                        "name")
    for flag, given in inputs.items():
        if given is not None and _stat(Path(given), flag, given) is not None \
                and same_file(path, Path(given)):
            raise DataError(f"--out {out}: is an input ({flag} {given}); choose another "
                            "output")
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise DataError(f"--out {out}: {parent} is a file, so no folder can be made under it")
    if not new_folder and parent != path.parent:
        raise DataError(f"--out {out}: folder {path.parent} does not exist")
    if st is not None and not overwrite:
        raise DataError(f"--out {out}: exists; choose another name or add --overwrite to "
                        "replace it")


def make_folder(out: str | Path) -> Path:
    """Make the output folder ``out`` (and its parents) before any work; one DataError
    naming it when that is impossible (under a file, a read-only or virtual file system
    such as /proc)."""
    path = Path(out)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise DataError(f"--out {out}: cannot make this folder "
                        f"({err.strerror or type(err).__name__})") from err
    return path


@contextmanager
def output_folder(out: str | Path) -> Iterator[Path]:
    """:func:`make_folder` for the block; when the block raises (a refusal, Ctrl-C) and
    the folder was made here and is still empty, it is removed again, so a refused
    command leaves nothing behind."""
    path = Path(out)
    made = _missing(path)
    make_folder(path)
    try:
        yield path
    except BaseException:
        _remove_empty(made)
        raise


def _missing(path: Path) -> list[Path]:
    """The folders of ``path`` (itself included) that do not exist yet, deepest first."""
    out: list[Path] = []
    while not path.exists() and path != path.parent:
        out.append(path)
        path = path.parent
    return out


def _remove_empty(folders: list[Path]) -> None:
    """Remove ``folders`` (deepest first) that are there and empty: what a refused
    command made and did not use."""
    for folder in folders:
        try:
            folder.rmdir()
        except OSError:
            break    # not empty (or gone): the ones above it are not empty either


@contextmanager
def _writing(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` (its folder made) to write into, renamed onto
    ``path`` when the block ends normally, removed when it raises
    (:func:`calib.report.replacing`); an OSError is a DataError naming ``path``, and so
    is a ``path`` that is there and is not a regular file (a FIFO, a device), which is
    left as it is."""
    path = Path(path)
    kind = _not_regular(_stat(path, "--out", path))
    if kind is not None:
        raise DataError(f"--out {path}: is {kind}, not a regular file; it is not replaced")
    made = _missing(path.parent)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with replacing(path) as tmp:
            yield tmp
    except OSError as err:
        _remove_empty(made)
        raise DataError(f"--out {path}: cannot write it ({err.strerror or err})") from err
    except BaseException:
        _remove_empty(made)
        raise


def write_out(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically, making its folder; a DataError naming it
    when that cannot be done (a parent that is a file, no write access, a full disk)."""
    with _writing(path) as tmp:
        tmp.write_text(text, newline="")


def write_csv(path: str | Path, header: Sequence[str],
              rows: Iterable[Sequence[object]]) -> None:
    """Write a CSV (``header``, then ``rows`` of cells, streamed) to ``path`` atomically,
    making its folder; the errors of :func:`write_out`. A row that raises part-way
    (a signal, a bad cell) leaves the previous file whole and no temporary."""
    with _writing(path) as tmp, tmp.open("w", newline="") as handle:
        w = csv.writer(handle)
        w.writerow(header)
        w.writerows(rows)


def check_written(flag: str, written: Iterable[Path], inputs: Mapping[str, str | Path | None],
                  overwrite: bool, why: str) -> None:
    """Refuse, before any work, the files a command will write beside or into its
    output (``flag`` names that output in the message; ``why`` says why the file is
    written): a DataError when one is a directory or anything else not a regular file
    (a FIFO, a device, a loop of links; with ``overwrite`` too), one of the ``inputs``
    (by what names it; a link to an input counts; with ``overwrite`` too) or, without
    ``overwrite``, an existing file."""
    for path in written:
        try:
            mode: int | None = path.stat().st_mode
        except (FileNotFoundError, NotADirectoryError):
            mode = None
        except OSError as err:
            raise DataError(f"{flag}: {path}, where {why}, cannot be used "
                            f"({err.strerror or type(err).__name__})") from err
        if mode is not None and stat.S_ISDIR(mode):
            raise DataError(f"{flag}: {path} is a directory, where {why}; remove it or "
                            "choose another folder")
        if mode is not None and not stat.S_ISREG(mode):
            raise DataError(f"{flag}: {path} is not a regular file, where {why}; it is not "
                            "replaced: choose another folder")
        for name, given in inputs.items():
            if given is not None and same_file(path, Path(given)):
                raise DataError(f"{flag}: {path}, where {why}, is an input ({name} {given}); "
                                "choose another folder")
        if mode is not None and not overwrite:
            raise DataError(f"{flag}: {path} exists, where {why}; choose another folder or "
                            "add --overwrite to replace it")


def write_together(out: str | Path, folder: str | Path, write: Callable[[Path], None], *,
                   last: str | None = None) -> None:
    """Write a set of files into ``folder`` as one: ``write(stage)`` writes them into a
    temporary folder in ``folder`` (made here, with ``folder``), then each is renamed
    into place (``last``, e.g. T.csv, last). A failure or a signal while writing leaves
    every previous file whole and the stage removed; an OSError is one DataError naming
    ``out`` (the ``--out`` given: T.csv, or the folder)."""
    with output_folder(folder) as where:
        try:
            stage = Path(tempfile.mkdtemp(prefix=f".{Path(out).name}.", suffix=".part",
                                          dir=where))
        except OSError as err:
            raise DataError(f"--out {out}: cannot write in {where} "
                            f"({err.strerror or err})") from err
        try:
            write(stage)
            for name in sorted((p.name for p in stage.iterdir()), key=lambda n: n == last):
                os.replace(stage / name, where / name)
        except OSError as err:
            raise DataError(f"--out {out}: cannot write its files in {where} "
                            f"({err.strerror or err})") from err
        finally:
            shutil.rmtree(stage, ignore_errors=True)


__all__ = [
    "check_out",
    "check_written",
    "make_folder",
    "output_folder",
    "same_file",
    "write_csv",
    "write_out",
    "write_together",
]
