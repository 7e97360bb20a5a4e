"""``UserError``: the one family of errors that mean "what was asked for is wrong", not "the code is wrong".

Every check of an input (a config value, an option, a case file, a data set, a checkpoint, a command's
arguments) raises a ``UserError`` or a subclass, with a message that names the problem; the command line
prints it as one line. Any other exception is a bug and keeps its traceback. It subclasses ``ValueError``,
so code that catches ``ValueError`` around an input check keeps working.
"""

from __future__ import annotations


class UserError(ValueError):
    """A problem with what the user asked for; ``rodforesight`` prints it as one line, exit status 2."""
