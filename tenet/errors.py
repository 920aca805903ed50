"""One exception type for every mistake a user can make, so the CLIs can report it in one line."""


class TenetError(Exception):
    """A user-facing error: the CLI prints `prog: error: <message>` on one line and exits with 2."""
