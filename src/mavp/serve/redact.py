"""Log lines never carry a token: a filter for the websockets loggers of the server and client.

At DEBUG level websockets logs every handshake header, ``Authorization: Bearer <token>``
included. ``RedactSecrets`` rewrites such records (message and traceback text) before any
handler sees them: the value of an ``Authorization`` header and whatever follows ``Bearer``
become ``***``. It is attached to ``mavp.serve.websockets`` (server) and
``mavp.serve.client.websockets`` (client), the loggers mavp hands to websockets.
"""

from __future__ import annotations

import logging
import re

_PATTERNS = (re.compile(r"(?i)(authorization\W{0,3})[^\r\n]*"), re.compile(r"(?i)(bearer\s+)[^\s'\"]+"))
MASK = "***"


def redact(text: str) -> str:
    for pattern in _PATTERNS:
        text = pattern.sub(lambda m: m.group(1) + MASK, text)
    return text


class RedactSecrets(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        try:
            text = record.getMessage()
        except Exception:  # a record that cannot be formatted is the handler's problem, not ours
            return True
        clean = redact(text)
        if clean != text:
            record.msg, record.args = clean, ()
        if record.exc_info and not record.exc_text:
            record.exc_text = redact(logging.Formatter().formatException(record.exc_info))
        return True


def redacted_logger(name: str) -> logging.Logger:
    """``logging.getLogger(name)`` with the filter attached (once)."""
    logger = logging.getLogger(name)
    if not any(isinstance(f, RedactSecrets) for f in logger.filters):
        logger.addFilter(RedactSecrets())
    return logger
