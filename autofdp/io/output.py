"""Writing outputs safely: nothing half-written, nothing left behind, inputs never touched.

Every file autofdp writes goes to a temporary name in the target's own folder (the same file
system, so the final ``os.replace`` is atomic) and is renamed into place only when complete; on
any error, or Ctrl-C, the temporary file is removed. Folders of frames are staged the same way.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from autofdp.errors import OutputError

#: A stop (Ctrl-C, SIGTERM) that the CLI received: the exception its handler raised. Python can
#: swallow an exception raised while it runs a ``__del__`` or a C library's callback ("Exception
#: ignored in ..."), so no output is moved into place once a stop was asked for.
_stop: list[BaseException] = []


def request_stop(reason: BaseException) -> None:
    """Remember that the run must stop (the CLI's signal handlers call this before raising)."""
    _stop[:] = [reason]


def clear_stop() -> None:
    """Forget a requested stop (at the start and end of a CLI run)."""
    _stop.clear()


def stop_requested() -> BaseException | None:
    """The stop asked for, or None."""
    return _stop[0] if _stop else None


def _raise_if_stopped() -> None:
    if _stop:
        raise _stop[0]


def check_writable(path: str | os.PathLike[str]) -> Path:
    """Raise OutputError unless ``path`` names a file in an existing folder; return it."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise OutputError(f"{path}: is a directory; give a file name for the output")
    if not folder.is_dir():
        raise OutputError(f"{path}: folder {folder} does not exist; create it first")
    return path


def _umask() -> int:
    """The process umask (reading it means setting it, so it is set straight back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def temporary_sibling(path: str | os.PathLike[str], suffix: str = ".tmp") -> Path:
    """A new empty temporary file beside ``path`` (for tools that write by name, like ffmpeg).

    It has the mode a plain ``open()`` would give; the caller renames it onto ``path`` with
    ``os.replace`` or removes it.

    Raises
    ------
    OutputError
        The folder does not exist or is not writable.
    """
    path = check_writable(path)
    folder = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=suffix)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write in {folder} ({exc.strerror})") from None
    os.close(fd)
    # mkstemp creates the file 0600; give it the mode a plain open() would have.
    os.chmod(tmp, 0o666 & ~_umask())
    return Path(tmp)


def write_atomic(path: str | os.PathLike[str], data: bytes | str) -> Path:
    """Write ``data`` (text is UTF-8 with ``\\n`` line ends) to ``path`` atomically.

    Raises
    ------
    OutputError
        The folder does not exist or cannot be written; nothing is left behind.
    """
    path = check_writable(path)
    raw = data.encode("utf-8") if isinstance(data, str) else data
    tmp = temporary_sibling(path)
    try:
        tmp.write_bytes(raw)
        _raise_if_stopped()
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"{path}: cannot write ({exc.strerror})") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


@contextlib.contextmanager
def staged_dir(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary folder whose files are moved into ``path`` when the block succeeds.

    ``path`` is created if missing; files of an existing folder with the same names are
    replaced (each by ``os.replace``), others are kept. On an exception the staging folder is
    removed and ``path`` is untouched.

    Raises
    ------
    OutputError
        ``path`` is a file, or its parent does not exist or is not writable.
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if path.exists() and not path.is_dir():
        raise OutputError(f"{path}: exists and is not a folder")
    if not parent.is_dir():
        raise OutputError(f"{path}: folder {parent} does not exist; create it first")
    try:
        stage = Path(tempfile.mkdtemp(dir=parent, prefix=f".{path.name}.", suffix=".tmp"))
    except OSError as exc:
        raise OutputError(f"{path}: cannot write in {parent} ({exc.strerror})") from None
    try:
        yield stage
        _raise_if_stopped()
        if not path.exists():
            os.replace(stage, path)
            return
        for item in sorted(stage.iterdir()):
            os.replace(item, path / item.name)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc.strerror})") from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)


#: Kinds of output and the suffixes each accepts; a wrong one is refused with what to use instead.
OUTPUT_SUFFIXES = {
    "video": (".mp4", ".m4v", ".mov"),
    "glb": (".glb",),
    "picture": (".png",),
    "rig": (".json",),
    "fap": (".fap",),
    "csv": (".csv",),
    "folder": None,
}
_INSTEAD = {
    ".glb": "--glb NAME.glb writes a GLB",
    ".gltf": "--glb NAME.glb writes a GLB",
    ".png": "--sheet NAME.png writes a contact sheet, --frames-dir DIR every frame",
    ".jpg": "--sheet NAME.png writes a contact sheet, --frames-dir DIR every frame",
    ".obj": "--obj-dir DIR writes an OBJ sequence",
    ".mp4": "-o NAME.mp4 writes the video",
}


def _identity(path: Path) -> tuple[int, int] | None:
    """``(device, inode)`` of an existing file (links resolved), or None."""
    try:
        stat = path.stat()
    except OSError:
        return None
    return stat.st_dev, stat.st_ino


def check_output_paths(
    outputs: dict[str, tuple[str, str | os.PathLike[str] | None]],
    inputs: dict[str, str | os.PathLike[str] | None],
) -> None:
    """Refuse, before any work, an output that is an input, is used twice, or has the wrong kind.

    Parameters
    ----------
    outputs : dict of str to (kind, path or None)
        What the run will write, keyed by how the user named it (``"-o"``, ``"--glb"``,
        ``"the overview picture"``); ``kind`` is a key of :data:`OUTPUT_SUFFIXES`. None paths
        are skipped.
    inputs : dict of str to path or None
        Every file the run reads, keyed by what it is (``"mesh"``, ``"rig"``, ``"FAP file"``,
        ``"texture of head.obj"``).

    Raises
    ------
    OutputError
        Naming the option, the path, and what to do. Paths are compared after resolving links:
        the same ``(device, inode)`` for existing files, the same real path otherwise.
    """
    held = {}
    for what, path in inputs.items():
        if path is not None and (ident := _identity(Path(path))) is not None:
            held.setdefault(ident, what)
    claimed: dict[str, str] = {}
    for flag, (kind, path) in outputs.items():
        if path is None:
            continue
        path = Path(path)
        folder = kind == "folder"
        if not folder and (path.name in ("", ".", "..") or path.is_dir()):
            raise OutputError(f"{flag} {path}: is a folder; give a file name")
        parent = path.parent if str(path.parent) else Path(".")
        if not parent.is_dir():
            raise OutputError(f"{flag} {path}: folder {parent} does not exist; create it first")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise OutputError(f"{flag} {path}: folder {parent} is not writable")
        allowed = OUTPUT_SUFFIXES[kind]
        suffix = path.suffix.lower()
        if allowed is not None and suffix not in allowed:
            instead = _INSTEAD.get(suffix, "") if kind == "video" else ""
            raise OutputError(f"{flag} {path}: must end in {' or '.join(allowed)}"
                              + (f"; {instead}" if instead else ""))
        ident = _identity(path)
        if ident is not None and ident in held:
            raise OutputError(f"{flag} {path}: is the {held[ident]}, an input of this run; "
                              "choose another name (inputs are never overwritten)")
        real = os.path.realpath(path)
        if real in claimed:
            raise OutputError(f"{flag} {path}: is also where {claimed[real]} goes; give each "
                              "output its own name")
        claimed[real] = f"{flag} {path}" if flag.startswith("-") else flag
        if folder and path.exists() and not path.is_dir():
            raise OutputError(f"{flag} {path}: exists and is not a folder")


class StagedOutputs:
    """The outputs of one run, written into hidden staging folders and moved into place together.

    Use as a context manager: :meth:`path` gives the name to write each output to; when the block
    ends without an exception every staged output is renamed onto its final path (an output
    folder's files are moved into an existing folder one by one), with the output folders locked
    (``flock``) so that two runs writing the same outputs do not interleave; on any exception
    (Ctrl-C and SIGTERM included, once the CLI turns them into exceptions) the staging folders
    are removed and no final path is touched.
    """

    def __init__(self) -> None:
        self._stages: dict[Path, Path] = {}
        self._items: list[tuple[Path, Path]] = []

    def path(self, final: str | os.PathLike[str]) -> Path:
        """The staging name of ``final`` (same folder, so the rename is atomic)."""
        final = Path(final)
        parent = (final.parent if str(final.parent) else Path(".")).resolve()
        if parent not in self._stages:
            try:
                self._stages[parent] = Path(tempfile.mkdtemp(dir=parent, prefix=".autofdp-",
                                                             suffix=".tmp"))
            except OSError as exc:
                raise OutputError(f"{final}: cannot write in {parent} ({exc.strerror})") from None
        staged = self._stages[parent] / final.name
        self._items.append((staged, final))
        return staged

    def commit(self) -> list[Path]:
        """Move every staged output that was written onto its final path; return those paths."""
        import fcntl

        _raise_if_stopped()
        done = []
        handles = []
        try:
            for folder in sorted(self._stages):
                handle = os.open(folder, os.O_RDONLY)
                handles.append(handle)
                fcntl.flock(handle, fcntl.LOCK_EX)
            for staged, final in self._items:
                if not staged.exists():
                    continue
                if staged.is_dir() and final.is_dir():
                    for item in sorted(staged.iterdir()):
                        os.replace(item, final / item.name)
                else:
                    os.replace(staged, final)
                done.append(final)
        except OSError as exc:
            raise OutputError(f"cannot move the outputs into place ({exc})") from None
        finally:
            for handle in handles:
                os.close(handle)
        return done

    def discard(self) -> None:
        """Remove the staging folders and whatever is in them."""
        for stage in self._stages.values():
            shutil.rmtree(stage, ignore_errors=True)
        self._stages.clear()

    def __enter__(self) -> StagedOutputs:
        return self

    def __exit__(self, kind, value, tb) -> None:
        try:
            if kind is None:
                self.commit()
        finally:
            self.discard()
