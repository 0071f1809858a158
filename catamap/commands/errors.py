"""The commands' own error: bad options or arguments, printed by the CLI as
one line with exit status 2 (like ``InputError`` and ``CalibrationError``)."""


class CommandError(Exception):
    """A user-facing error: printed without a traceback, exit code 2."""
