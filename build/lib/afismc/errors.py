"""The errors every layer raises and the command line maps to exit codes (2 bad input, 3 output).

Kept apart from everything heavy, so that the command line can name them without importing
numpy or numba (``afismc --help`` starts in a few tens of milliseconds).
"""


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message names where, which key and why."""


class RecordError(ValueError):
    """A file that is not a whole, valid afismc record (an MCAP or an .rrd); the message names the
    file and why."""


class OutputError(RuntimeError):
    """An output file or folder that cannot be written (disk full, file-size limit, permissions);
    the message names the path."""
