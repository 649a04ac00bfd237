"""The project's exception tree, rooted here because `simulator` is the bottom layer.

Every error raised on bad input derives from `BearingMonitorError`, so the CLI can turn any of them into
one line on stderr and exit status 2 without catching programming errors by accident.
"""


class BearingMonitorError(Exception):
    """Base of every error this project raises deliberately."""


class InputError(BearingMonitorError, ValueError):
    """A value, file or stream that does not fit what it claims to be (bad input, not a bug)."""


class UnknownBearingError(InputError, LookupError):
    """A bearing name that is not in the catalogue; the message lists close matches."""
