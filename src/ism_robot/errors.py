"""The one exception type for bad user input."""


class InputError(ValueError):
    """Bad input from the user: a file, a key, a value or an array shape.

    The message names the culprit (file, key or argument). The CLI turns it into exit code 2.
    """


class ComponentError(RuntimeError):
    """A compiled component (a reaching law, ...) raised during a run, which stopped there.

    The message names the component, the sample time and the error. The CLI turns it into one
    line and exit code 1, with no result file written. ``scenario`` is the index of the failed
    scenario in its batch, when there is one; ``time_s`` the sample time it failed at, when known.
    """

    scenario: int | None = None
    time_s: float | None = None


class SimulationError(RuntimeError):
    """The simulation left the finite numbers (gains or step too large for the plant).

    ``scenario`` is the index of the failed scenario in its batch, when there is one; ``time_s``
    the instant the state was found not finite, when known.
    """

    scenario: int | None = None
    time_s: float | None = None


def counted(n: int, noun: str, plural: str | None = None) -> str:
    """``n`` and the noun agreeing with it: ``counted(1, "joint")`` is "1 joint", ``counted(3,
    "entry", "entries")`` is "3 entries"."""
    return f"{n} {noun if n == 1 else (plural or noun + 's')}"


def shown(value, limit: int = 80) -> str:
    """``repr(value)`` cut to fit a one-line message: a message names a value, it does not echo a file."""
    text = value if isinstance(value, str) else repr(value)
    if "\n" in text or "\r" in text:  # a message is one line: a multi-line text's lines joined
        text = " / ".join(line.strip() for line in text.splitlines() if line.strip())
    return text if len(text) <= limit else f"{text[:limit - 20]}... ({len(text):,} characters)"
