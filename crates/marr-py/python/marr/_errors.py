"""The exceptions marr raises (the Rust side raises these classes by name).

- ``MarrError``: any error of the marr library (too few points for a fit, a pipeline that
  refused its input, parameters the library rejected). Its message is the Rust error's,
  with its causes joined by ": ".
- ``MarrIOError``: a file could not be read, parsed or written (or an output exists and
  ``overwrite`` was not asked for). It is both a ``MarrError`` and an ``OSError``.
- Bad arguments found before any work (array shapes, dtypes, unknown option names) raise
  the built-in ``ValueError``.
"""


class MarrError(Exception):
    """An error of the marr library, carrying the Rust error's message."""


class MarrIOError(MarrError, OSError):
    """A file marr could not read, parse or write."""


MarrError.__module__ = "marr"
MarrIOError.__module__ = "marr"
