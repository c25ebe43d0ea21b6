"""Write results so that a failed run leaves the previous results untouched.

Every output goes to a temporary name in the same folder and is renamed into place only
once all of a command's outputs are complete (``../shared/FORMATS.md``, command-line
conventions).

Temporary files are created private (mode 0600); before the rename each gets the mode the
destination already has, or, for a new file, the usual ``0666 & ~umask``, as ``open`` would
give it.
"""
import contextlib
import json
import os
import pathlib
import stat
import tempfile

from .errors import InputError


def plain_zeros(value):
    """``value`` (JSON-like: dicts, lists, tuples, floats ...) with every ``-0.0`` made ``0.0``.

    A computed zero's sign depends on the last bits of the arithmetic, which differ between
    processors (``../shared/NOTES.md``, "Determinism across machines"); writing it would make
    one machine's output text differ from another's for the same number (issue 10). Adding
    ``0.0`` turns ``-0.0`` into ``0.0`` (IEEE 754, round to nearest) and leaves every other
    float as it is.
    """
    if isinstance(value, float):
        return value + 0.0
    if isinstance(value, dict):
        return {key: plain_zeros(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain_zeros(item) for item in value]
    return value


def json_text(value, indent=2):
    """The JSON text every FaceSynth output uses: no NaN or infinity, no negative zero, a final
    newline. ``indent=None`` gives one line (for printing one result per line)."""
    return json.dumps(plain_zeros(value), indent=indent, allow_nan=False) + ("\n" if indent is not None else "")


def _final_mode(path):
    """The mode a file written at ``path`` should have: the existing file's, else 0666 & ~umask."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        return 0o666 & ~_umask()


def _umask():
    """The process umask: read where Linux shows it (setting it, the only portable way, briefly
    changes it for every thread, Blender's included)."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_bytes(path, data):
    """Write ``data`` to ``path`` through a temporary file and a rename (``OSError`` if it cannot)."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
        os.chmod(tmp, _final_mode(path))
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path, text):
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path, value):
    atomic_write_text(path, json_text(value))


class StagedOutputs:
    """Collect a command's outputs and move them into place together.

    >>> with StagedOutputs() as out:            # doctest: +SKIP
    ...     out.write_json("run/cameras.json", cameras)
    ...     out.write_bytes("run/fitted.obj", obj_bytes)
    ... # both appear only here, when the block ends without an exception

    Each file is first written to a temporary name beside its destination; on an exception
    they are all removed and nothing at the destinations changes. A destination that cannot be
    written (its folder cannot be made, it is a folder, no permission) is an ``InputError``
    naming it, raised before any output is moved into place where that can be known.
    """

    def __init__(self):
        self._staged = []
        self._made = []  # folders path_for made, outermost first (removed again on failure)

    def __enter__(self):
        return self

    def path_for(self, path):
        """A temporary path to write ``path``'s content to (e.g. for Pillow's ``save``)."""
        path = pathlib.Path(path)
        if path.is_dir():
            raise InputError("cannot write the output: it is a folder", source=str(path))
        for folder in (path.parent, *path.parent.parents):
            if folder.exists() and not folder.is_dir():  # (mkdir would say only "File exists")
                raise InputError("cannot write the outputs there: it is a file, not a folder", source=str(folder))
            if folder.exists():
                break
        try:
            missing = [folder for folder in reversed(path.parent.parents) if not folder.exists()]
            missing += [path.parent] if not path.parent.exists() else []
            path.parent.mkdir(parents=True, exist_ok=True)
            self._made += missing
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
        except OSError as error:
            raise InputError(f"cannot write the output ({error.strerror or error})", source=str(path)) from None
        os.close(fd)
        self._staged.append((pathlib.Path(tmp), path))
        return pathlib.Path(tmp)

    def write_bytes(self, path, data):
        self.path_for(path).write_bytes(data)

    def write_text(self, path, text):
        self.write_bytes(path, text.encode("utf-8"))

    def write_json(self, path, value):
        self.write_text(path, json_text(value))

    def __exit__(self, kind, value, traceback):
        if kind is None:
            current = None
            try:
                for tmp, final in self._staged:
                    current = final
                    if final.is_dir():
                        raise InputError("cannot write the output: it is a folder", source=str(final))
                    os.chmod(tmp, _final_mode(final))
                for tmp, final in self._staged:
                    current = final
                    os.replace(tmp, final)
            except OSError as error:
                self._remove_temporaries()
                raise InputError(f"cannot write the output ({error.strerror or error})",
                                 source=str(current)) from None
            except BaseException:
                self._remove_temporaries()
                raise
        else:
            self._remove_temporaries()
        return False

    def _remove_temporaries(self):
        for tmp, _ in self._staged:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
        # Nothing half-written: not even an empty output folder (innermost first; one that
        # something else has put files in meanwhile stays).
        for folder in reversed(self._made):
            with contextlib.suppress(OSError):
                folder.rmdir()
