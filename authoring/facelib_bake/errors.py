"""Exit codes and the error type every command raises for bad input."""
EXIT_OK = 0
EXIT_FINDINGS = 1   # findings of severity error
EXIT_USAGE = 2      # usage error or unreadable input


class FaceLibError(Exception):
    """An error the user can fix; printed as one line, never as a traceback."""

    exit_code = EXIT_USAGE

    def __init__(self, message: str, code: str = "input.unreadable", exit_code: int | None = None):
        super().__init__(message)
        self.code = code
        if exit_code is not None:
            self.exit_code = exit_code

    def __reduce__(self):   # travels whole from a bake worker (workers.py), code included
        return (type(self), (str(self), self.code, self.exit_code))
