"""One exception type for problems a user can fix (bad task, bad config, missing data).

The CLI prints these as a single line instead of a traceback.
"""


class AldaError(Exception):
    """A user-facing error: the message names the problem and the accepted values."""
