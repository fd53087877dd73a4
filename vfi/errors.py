"""The one error type of bad user input.

``InputError`` is what every check of an option, of a file or directory an
option names, or of a config file raises, before anything is built or
written. The ``vfi`` command prints it as ``vfi: error: ...`` and exits with
status 2; any other exception is a bug or a failure of the run itself and
ends in a traceback with status 1, so a bug never passes for bad input. It
is a ``ValueError``: code that catches ``ValueError`` keeps working.
"""

from __future__ import annotations


class InputError(ValueError):
    """An option, a file an option names, or a config file is bad; the message
    names it, the value and what is allowed."""
