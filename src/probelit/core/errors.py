"""The project's own exception: errors a user can cause (bad file, no marker, wrong option).

The command line shows it as one line and exits with status 2; any other exception is a bug.
"""


class ProbelitError(Exception):
    """A user-caused error. ``str(err)`` is one line naming the input and what is wrong."""
