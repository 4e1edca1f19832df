"""The one command-line voice of every ``isac`` subcommand.

- ``--help`` shows every option's choices (argparse's ``{a,b}``) and default: the
  formatter appends ``(default: X)`` unless the help text already says what the default is.
- Errors are one line on stderr, ``isac <sub>: error: <what>``.
- Exit codes: 0 success, :data:`USAGE_ERROR` (2) for bad input (options, paths, files the
  user named), :data:`RUNTIME_ERROR` (1) for a run that failed (a process died, a solver
  gave up, a graph did not answer), :data:`FLIGHT_VIOLATIONS` (3) for a mission that flew to
  the end but missed a bound of its flight verdict (``isac_analysis.verdict``).
"""
from __future__ import annotations

import argparse
import sys
from typing import Any, Callable, NoReturn

USAGE_ERROR = 2
RUNTIME_ERROR = 1
FLIGHT_VIOLATIONS = 3   # `isac mission`: completed with violations (metrics.json `verdict`)


def _show(default: Any) -> str:
    if isinstance(default, (list, tuple)):
        return ' '.join(str(d) for d in default)
    return str(default)


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions kept as written; ``(default: X)`` after every option that has one."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ''
        if (action.nargs == 0 or action.default is None or action.default is argparse.SUPPRESS
                or action.required or not action.option_strings or 'default' in text.lower()):
            return text
        return f'{text} (default: {_show(action.default).replace("%", "%%")})'.strip()


class ArgumentParser(argparse.ArgumentParser):
    """argparse with :class:`HelpFormatter` and one-line usage errors (exit 2)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault('formatter_class', HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        print(f'{self.prog}: error: {message} (see {self.prog} --help)', file=sys.stderr)
        sys.exit(USAGE_ERROR)


def checked(check: Callable[[str], Any]) -> Callable[[str], Any]:
    """An argparse ``type`` from a function that raises ValueError with a one-line message: the
    error line says that message (argparse's own would say only "invalid <name> value")."""
    def convert(text: str) -> Any:
        try:
            return check(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    convert.__name__ = getattr(check, '__name__', 'value')
    return convert


def output_dir_error(path: Any, option: str = '--out') -> str:
    """Why ``path`` cannot be (or become) an output directory, or ''.  Checked before any work:
    a file there (or in place of one of its parents) would otherwise surface as a
    NotADirectoryError once the run is over."""
    from pathlib import Path
    p = Path(path)
    for q in (p, *p.parents):
        if q.exists():
            if not q.is_dir():
                what = '' if q == p else f' (its parent {q} is a file)'
                return f'{option} {p} is not a directory{what}; choose another {option}'
            return ''
    return ''


def fail(prog: str, message: str, code: int = RUNTIME_ERROR) -> int:
    """Print ``prog: error: message`` on stderr; returns ``code`` for ``return fail(...)``."""
    print(f'{prog}: error: {message}', file=sys.stderr, flush=True)
    return code
