"""The project's exceptions.

`InputError` is what every bad user input becomes, whether it is detected in
Python or in the Rust core (the binding raises this same class).  The CLI turns
it into a one-line message and exit code 2.
"""


class InputError(ValueError):
    """A user-supplied value is invalid: the message names the field, the value
    given and what is allowed."""


class RigFault(RuntimeError):
    """The safety supervisor stopped a run on a rig; the message names the cause."""
