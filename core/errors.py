"""The error types the core raises for things the user can get wrong.

Operators and the command line turn these into one-line reports; anything else escaping the
core is a bug, not a user error.
"""


class ContourMocapError(Exception):
    """Base of every error caused by the user's input, worded for the artist."""


class InputError(ContourMocapError):
    """Input data that cannot be used (empty mask, wrong image size, too few tracks...)."""


class ParseError(ContourMocapError):
    """A file that does not follow its format: names the file, line, column and what was expected."""

    def __init__(self, path, line, column, expected, found=None):
        self.path = str(path)
        self.line = line
        self.column = column
        self.expected = expected
        self.found = found
        where = f"{self.path}:{line}:{column}" if column else f"{self.path}:{line}"
        message = f"{where}: expected {expected}"
        if found is not None:
            message += f", found {found!r}"
        super().__init__(message)
