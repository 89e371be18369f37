"""The one error convention of the ``python -m mi_lib.X`` commands.

A user error -- a bad argument or config value, a missing, unreadable or incompatible file, a full disk, a run that
diverged -- is one line on stderr, ``error: <message>``, and exit code 2. Anything else is a bug and keeps its
traceback; so does Ctrl-C (a command that wants its own exit code for it, like ``demo``'s 130, catches it itself).
A command's other deliberate exit codes (``own_room``'s 3: too little parallax) are its own return values.

    @user_errors
    def main(argv=None) -> int:
        ...
"""
from __future__ import annotations

import functools
import sys

from mi_lib.checkpoint import CheckpointError, NonFiniteWeights
from mi_lib.losses import NonFiniteLoss

__all__ = ["USER_ERRORS", "EXIT_USER_ERROR", "user_errors", "description", "parse_seeds"]

EXIT_USER_ERROR = 2  # what argparse returns for a bad command line, too

# CheckpointError is a ValueError; named for the reader. OSError covers missing files, permissions and a full disk.
USER_ERRORS = (ValueError, OSError, CheckpointError, NonFiniteLoss, NonFiniteWeights)


def user_errors(main):
    """Wrap a command's ``main(argv=None) -> int`` so that :data:`USER_ERRORS` become ``error: <message>`` on stderr
    and :data:`EXIT_USER_ERROR`; its own return value (0, 130, 3, ...) and every other exception pass through."""
    @functools.wraps(main)
    def wrapped(argv=None) -> int:
        try:
            return main(argv)
        except USER_ERRORS as e:
            print(f"error: {e}", file=sys.stderr)
            return EXIT_USER_ERROR
    return wrapped


def description(doc: str) -> str:
    """A command's ``--help`` description: the first paragraph of its module docstring, whole (its first line alone
    stops mid-sentence)."""
    return " ".join(doc.strip().split("\n\n")[0].split())


def parse_seeds(text: str) -> list[int]:
    """A ``--seeds`` argument ``"0,1,2"`` -> [0, 1, 2]; ValueError (a user error) unless distinct integers."""
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise ValueError(f"--seeds must be comma-separated integers, e.g. 0,1,2; got {text!r}") from None
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds must name one or more distinct seeds; got {text!r}")
    return seeds
