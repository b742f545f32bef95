"""The project's one user-facing error type."""


class D2M2NError(ValueError):
    """A user mistake (bad file, bad option, impossible request), with a one-line message.

    The command line prints ``d2m2n: error: <message>`` on stderr and exits with code 2; the
    Python API raises it. It subclasses ``ValueError`` so callers can catch either.
    """


class Failed(Exception):
    """A check that ran to its end and found what its report lists (``d2m2n check-paths``: a
    conflict): the command line prints the report and exits with code 1."""

    def __init__(self, report: str):
        super().__init__(report)
        self.report = report
