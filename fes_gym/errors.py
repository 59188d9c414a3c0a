"""The library's own exceptions. The commands (``fes_gym.cli``) report them on one line: an ``InputError``
with exit code 2, a ``SolveFailed`` with exit code 1."""


class InputError(ValueError):
    """Input that cannot be right (a file, an argument, a parameter): the caller must change it."""


class SolveFailed(RuntimeError):
    """A computation ran but its result is not acceptable (a failed or inaccurate solve); nothing is written."""
