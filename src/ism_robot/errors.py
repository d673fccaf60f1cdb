"""The one exception type for bad user input."""


class InputError(ValueError):
    """Bad input from the user: a file, a key, a value or an array shape.

    The message names the culprit (file, key or argument). The CLI turns it into exit code 2.
    """
