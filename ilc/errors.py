"""The one exception type for errors a user can cause (bad file, bad value, infeasible design)."""


class JetracerError(Exception):
    """A user-caused error: the message says what is wrong and how to fix it.

    The CLI prints it as one line on stderr and exits with code 2. Bugs are never
    wrapped in this type.
    """
