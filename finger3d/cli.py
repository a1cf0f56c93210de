"""The `finger3d` command: a thin dispatcher over ``finger3d.commands.<name>`` modules.

Each command module defines ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``. Project errors (``Finger3DError``) become a one-line message on stderr and
the error's exit code; nothing else is caught here.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__
from .errors import Finger3DError

# command name -> module under finger3d.commands (imported only when that command runs)
COMMANDS = {
    "run": "run",
    "batch": "batch",
    "bench": "bench",
    "synth": "synth",
    "train": "train",
    "train-refiner": "train_refiner",
    "eval-recon": "eval_recon",
    "eval-match": "eval_match",
    "report": "report",
    "calibrate": "calibrate",
    "app": "app",
    "compare": "compare",
    "fuse": "fuse",
}


def _load(module_name: str):
    return importlib.import_module(f"finger3d.commands.{module_name}")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The argument parser. With ``only``, just that command's module is imported (the others
    get bare placeholders), so ``finger3d run`` does not pay for torch or viser imports of
    commands that are not run; without it every command is loaded (for the full help)."""
    parser = argparse.ArgumentParser(
        prog="finger3d", description="Monocular 3D fingerprint reconstruction and unwarping from "
        "one contactless photo. `finger3d COMMAND --help` describes each command.")
    parser.add_argument("--version", action="version", version=f"finger3d {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        if only is not None and name != only:
            sub.add_parser(name, add_help=False)
            continue
        try:
            mod = _load(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != f"finger3d.commands.{module_name}":
                raise
            continue  # command not built yet
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def _chosen_command(argv: list[str]) -> str | None:
    """The command named in ``argv`` (the first token not starting with '-'), if known."""
    for token in argv:
        if not token.startswith("-"):
            return token if token in COMMANDS else None
    return None


def _one_line_warnings(command: str) -> None:
    """Show warnings (weak ridges, a runtime fallback) as one line each on stderr:
    ``finger3d COMMAND: warning: MESSAGE``, without Python's source-line echo."""
    import warnings

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        text = " ".join(str(message).split())
        print(f"finger3d {command}: warning: {text}", file=file or sys.stderr)

    warnings.showwarning = show


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    only = _chosen_command(argv)
    if only is None and argv and not {"-h", "--help"} & set(argv):
        only = ""  # --version or an unknown command: load no command module
    parser = build_parser(only=only)
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    _one_line_warnings(args.command)
    try:
        return int(args._run(args) or 0)
    except Finger3DError as err:
        print(f"finger3d {args.command}: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print(f"finger3d {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
