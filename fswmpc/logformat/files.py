"""Reading the files a log reader opens: regular files only, a size limit, UTF-8 text; one error type."""

from __future__ import annotations

from pathlib import Path

from fswmpc.schema import ConfigError, read_regular_file
from fswmpc.schema import decode_text as schema_decode_text


class LogFormatError(ConfigError):
    """A log file (or the run manifest beside it) cannot be used; the message names the file,
    where, and the fix. A :class:`~fswmpc.schema.ConfigError`: the command line prints it as one
    line with exit status 2."""


#: Largest log read [bytes]: an hour at 20 Hz is about 10 MB, 64 MiB several hours.
MAX_LOG_BYTES = 64 * 2**20
#: Largest run manifest read [bytes]: it holds the recipe's and the cell file's text (tens of kB).
MAX_MANIFEST_BYTES = 4 * 2**20


def read_file_bytes(path: str | Path, kind: str, max_bytes: int, error: type[ConfigError] = LogFormatError) -> bytes:
    """:func:`fswmpc.schema.read_regular_file` with the log readers' error type."""
    return read_regular_file(path, kind, max_bytes, error)


def decode_text(
    data: bytes, source: str, kind: str, error: type[ConfigError] = LogFormatError, lenient: bool = False
) -> str:
    """:func:`fswmpc.schema.decode_text` with the log readers' error type."""
    return schema_decode_text(data, source, kind, error, lenient)


def read_text_file(path: str | Path, kind: str, max_bytes: int, error: type[ConfigError] = LogFormatError) -> str:
    """The UTF-8 text of the regular file at ``path`` (:func:`read_file_bytes`, :func:`decode_text`)."""
    return decode_text(read_file_bytes(path, kind, max_bytes, error), str(Path(path)), kind, error)
