"""Command line: ``granpde run | info | dispersion | verify | plugs | regime | calibrate`` (also ``python -m granpde``).

Exit status: 0 success, 1 a run that stopped early (the file keeps what was
computed, with the reason), 2 invalid input or a run refused by the
pre-flight check (one line naming the key), 130 / 143 a run interrupted by
SIGINT / SIGTERM (:mod:`granpde.cli.run`), 141 standard output closed by its
reader (``granpde info CASE | head``: no traceback).

Each sub-command is a module of this package with ``add_parser(subparsers)``
(which sets ``func``, returning the exit status) and is listed in
:data:`COMMANDS`; :mod:`granpde.cli.common` adds the case argument and ``--set``,
and ``--json`` (``add_json_argument``): every ``--json`` output is printed by
``print_json``, strict JSON (RFC 8259) with NaN and infinities as null.
"""

from __future__ import annotations

import argparse
import gc
import sys

# The sub-commands' imports (py-pde, scipy, numba) create some 10^5 objects and no garbage; the cyclic
# collector's passes over them were ~0.08 s of every command's start-up (docs/benchmarks.md, issue 17
# session 5).  So no collection while importing (restored even if an import fails), then those objects
# frozen out of later passes.  The freeze has to come before the collector is re-enabled (a freeze in
# the entry point came after the first collection had already gone over them: +70 ms of import), so it
# also freezes a library user's objects alive at that moment: they are only never collected.
_GC_WAS_ENABLED = gc.isenabled()
gc.disable()
try:
    from .._version import __version__, record_command
    from ..parameters import CaseError
    from . import cache, calibrate, cases, dispersion, growth, info, plot, plugs, regime, run, sweep, verify, warmup

    gc.freeze()
finally:
    if _GC_WAS_ENABLED:
        gc.enable()

__all__ = ["COMMANDS", "EXIT_BROKEN_PIPE", "build_parser", "entry", "main"]

#: sub-commands, in the order ``granpde --help`` lists them
COMMANDS = (run, info, dispersion, verify, plugs, regime, calibrate, sweep, plot, growth, cases, warmup, cache)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="granpde", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="store_true", help="print the version")
    sub = parser.add_subparsers(dest="command")
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


#: exit status when the reader of standard output went away (``granpde info CASE | head``): 128 + SIGPIPE,
#: what a shell reports for a tool that SIGPIPE ended
EXIT_BROKEN_PIPE = 141


def entry() -> int:
    """Console entry point: :func:`main`, then, once ``granpde run`` has closed its file, an exit
    without the interpreter's teardown (which took 1-3 s on a loaded machine, after a Ctrl-C too).

    A closed pipe on standard output ends the command quietly with :data:`EXIT_BROKEN_PIPE`
    (the handling the Python docs give for SIGPIPE: Python ignores the signal, so a write
    raises BrokenPipeError; stdout is pointed at /dev/null so the final flush cannot raise again).
    """
    import os

    if sys.argv[1:2] == ["run"]:  # numba's extensions (rocket_fft) only where a run's kernels call an FFT
        from ..kernels import defer_numba_extensions

        defer_numba_extensions()
    try:
        code = main()
        sys.stdout.flush()
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    if run.FINISHED["closed"]:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


def main(argv=None) -> int:
    record_command(["granpde", *(sys.argv[1:] if argv is None else argv)])
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as err:  # argparse already printed a one-line usage error
        return int(err.code or 0)
    if args.version:
        print(__version__)
        return 0
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except CaseError as err:
        # one line, as every CaseError means to be: a library's message inside one may not be (xarray's list
        # of IO backends and links for a file it cannot read)
        print(f"granpde: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("granpde: interrupted", file=sys.stderr)
        return 130
