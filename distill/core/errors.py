"""The project's own errors: what the command line prints as one line instead of a traceback.

Everything else that escapes a command is a bug and shows as one (with its traceback).
``InputError`` is bad input the project detected (a file, a config field, a value): exit
code 2. Its subclasses name the kind (``ConfigError``, ``FrameStoreError``,
``CheckpointError``, ``MapError``, ``MessageError``). It is a ``ValueError``, so callers that
catch ``ValueError`` still do.
"""

from __future__ import annotations


class DistillError(Exception):
    """An error with a message written for the user; ``exit_code`` is the command's."""

    exit_code = 1


class InputError(DistillError, ValueError):
    """Bad input: the message names the file or field and what was expected."""

    exit_code = 2


class ConfigError(InputError):
    """A config section holds an unknown key or a value of the wrong kind."""
