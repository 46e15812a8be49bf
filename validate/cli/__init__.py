"""The ``rigval`` command line: parses, calls the library, prints.

Exit codes: 0 success (for protocol runs: every criterion conforms); 1 a criterion does
not conform; 2 usage or input error (a message naming the file and field, no traceback);
3 inconclusive (no non-conformity, but not every criterion could be shown to conform);
4 an unexpected internal error (with its traceback, for a bug report).

One module per command, each with two functions, the same in every module and documented here once:

* ``add_parser(sub)`` adds ``rigval <command>`` and its options to ``sub``, the subparsers action of
  :func:`build_parser`'s parser, and sets the command's ``run`` as the parsed namespace's ``func``;
* ``run(args) -> int`` (``run_rig``, ``run_stream`` for the two imports) runs the command on the parsed
  ``argparse.Namespace`` and returns its exit code, as above.

What they share is in :mod:`.common`. The command line is a thin layer: every command calls library functions.
"""

from __future__ import annotations

import argparse
import sys

from .. import __version__
from ..io.errors import InputError
from . import (acceptance, check, detect, history, import_files, map, protocols, recalibrate, report, resect, run,
               sign, simulate, track, trend)
from .common import EXIT_INPUT, EXIT_INTERNAL, EXIT_OK

#: the commands in the order ``rigval --help`` lists them
COMMANDS = (simulate, detect, resect, track, protocols, run, acceptance, check, import_files, recalibrate, history, map,
            trend, report, sign)


def build_parser() -> argparse.ArgumentParser:
    """``rigval``'s parser: one subcommand per module of :data:`COMMANDS`.

    Returns
    -------
    argparse.ArgumentParser
    """
    p = argparse.ArgumentParser(
        prog="rigval",
        description="Accuracy validation of multi-camera 6-DOF measurement rigs (Niu et al., Sensors 2019): "
                    "acceptance runs with HTML and PDF reports, single protocols, tracking, resection and "
                    "synthetic captures.",
        epilog="Exit codes: 0 success or conforms, 1 does not conform, 2 usage or input error, 3 inconclusive, "
               "4 internal error. Example: rigval acceptance")
    p.add_argument("--version", action="version", version=f"rigval {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.add_parser(sub)
    return p


def main(argv=None) -> int:
    """Run ``rigval`` on a command line: a user's mistake is one line on stderr, never a traceback.

    Parameters
    ----------
    argv : list of str, optional (default ``sys.argv[1:]``).

    Returns
    -------
    int, the exit code: 0 success or conforms, 1 does not conform, 2 usage or input error, 3 inconclusive,
    4 internal error.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = args.func(args)
        sys.stdout.flush()                   # a closed pipe shows here, not in the interpreter's exit
        return code
    except InputError as exc:                # every user mistake is one, naming its file and field
        print(f"rigval: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except FileExistsError as exc:
        print(f"rigval: error: {exc} (use --force to replace it)", file=sys.stderr)
        return EXIT_INPUT
    except BrokenPipeError:                  # the reader went away (e.g. piped into head): not an error
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except OSError as exc:                   # an output that cannot be written (read-only, full disk, name)
        if exc.filename is None and exc.errno is None:
            raise
        target = exc.filename or "an output file"
        print(f"rigval: error: cannot write {target}: {exc.strerror or exc}; nothing was left under its name",
              file=sys.stderr)
        return EXIT_INPUT
    except Exception:                        # a bug: keep the traceback for the report
        import traceback
        traceback.print_exc()
        print("rigval: internal error (exit 4); please report it with the traceback above", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
