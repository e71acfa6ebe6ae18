"""The one exception type for errors a user can cause (bad file, bad value, infeasible design)."""


class JetracerError(Exception):
    """A user-caused error: the message says what is wrong and how to fix it.

    The CLI prints it as one line on stderr and exits with code 2. Bugs are never
    wrapped in this type. The message is one printable line by construction: a control
    character it quotes from the user's input (a newline or NUL in a name or a --set
    value) is shown escaped (`\\n`, `\\x00`).
    """

    def __str__(self) -> str:
        text = super().__str__()
        if text.isprintable():
            return text
        return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
