"""The command line: ``python -m core COMMAND ...`` (conventions in ``../shared/FORMATS.md``).

Exit 0 on success; 2 for bad input or arguments, with one line on stderr naming the file and
the problem and no traceback; 3 when a fit ran but did not converge. Progress goes to stderr.
"""
import argparse
import os
import sys

from .commands import load_commands
from .errors import Cancelled, InputError

#: What --help says first (the docstring is for readers of the code, in its markup).
DESCRIPTION = ("FaceSynth's command line: photos to a textured head, expressions, Eigenfaces. Files as "
               "FORMATS.md describes them; bad input: one line and exit 2.")


class _ArgumentParser(argparse.ArgumentParser):
    def error(self, message):
        # argparse's own exit code is 2 already; keep its message to one line.
        self.exit(2, f"{self.prog}: {message}\n")


def _prog():
    """How the user called us: the installed ``facesynth`` command, or ``python -m core``."""
    name = os.path.basename(sys.argv[0] or "")
    return "facesynth" if name.lower().startswith("facesynth") else "python -m core"


def build_parser(argv=None):
    """The parser of every command; given the command line ``argv``, of the command it starts
    with only (the rest are not imported), or of all when it starts otherwise (``--help``)."""
    parser = _ArgumentParser(prog=_prog(), description=DESCRIPTION)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_ArgumentParser)
    sub.required = True
    first = argv[0] if argv else None
    for module in load_commands(first if first and not first.startswith("-") else None):
        command = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(command)
        command.set_defaults(_run=module.run)
    return parser


def _keep_freed_memory():
    """Ask glibc's malloc (Linux) to keep freed blocks for reuse instead of returning them to
    the system: numpy's large temporaries (tens of MB per array at 2048^2) are otherwise
    mapped afresh and page-faulted in every time (the bake spent a fifth of its CPU time in the
    kernel so, 350 000 faults at 2048^2, 150 000 with this). One heap for all threads
    (M_ARENA_MAX 1): the bake's photo threads otherwise get arenas of their own, which give
    their freed blocks back to the system as these settings do not ask (1024^2: 115 000 faults
    -> 65 000, system time 0.4-0.7 -> 0.2-0.4 s; the few big allocations do not contend for
    the one lock). A command-line process only (not Blender's): its memory is returned when
    it exits. Elsewhere, or if refused: nothing."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None)
        m_trim_threshold, m_mmap_threshold, m_arena_max = -1, -3, -8  # malloc.h
        libc.mallopt(m_arena_max, 1)  # before any thread: every thread then uses the main heap
        libc.mallopt(m_mmap_threshold, 1 << 30)  # blocks below 1 GiB come from the heap
        libc.mallopt(m_trim_threshold, (1 << 31) - 1)  # and its top is not trimmed
    except (OSError, AttributeError):
        pass


def main(argv=None):
    _keep_freed_memory()
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    try:
        code = args._run(args) or 0
        sys.stdout.flush()          # here, so that a closed pipe is caught below
        return code
    except BrokenPipeError:
        # stdout was closed early (``... | head -1``): stop quietly, as Unix tools do, and keep
        # the interpreter's final flush from printing a traceback.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except InputError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except Cancelled:
        print("cancelled", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def run():
    """The command line's entry point (``python -m core``, the ``facesynth`` command): ``main``,
    then, its output flushed and the exit handlers run, the process ends at once (``os._exit``)
    instead of the interpreter tearing itself down: freeing every module and array the command
    made, which the system reclaims in one go anyway, took a twentieth of a 1024^2 bake's CPU
    time here (``docs/benchmarks.md``, "Bake speed"). Only after ``main`` returns (an uncaught
    exception ends the usual way, with its traceback), not under a profiler or tracer (cProfile,
    coverage, trace: they report at the interpreter's exit), and not for code that calls ``main``."""
    code = int(main() or 0)
    if sys.getprofile() is not None or sys.gettrace() is not None:
        sys.exit(code)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except BrokenPipeError:  # (closed early: nothing left to lose, as ``main`` says)
            pass
        except (OSError, ValueError) as error:  # a full disk, say: as the interpreter's exit would
            print(f"error: cannot write the output ({error})", file=sys.stderr)
            code = 120
    try:
        import atexit

        atexit._run_exitfuncs()  # (CPython's own first step of shutting down; its handlers)
        import ctypes

        ctypes.CDLL(None).fflush(None)  # native libraries' buffered output, as exit() flushes it
    except (ImportError, OSError, AttributeError, TypeError):
        pass
    os._exit(code)
