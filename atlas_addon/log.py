"""bpy-free logging for the whole add-on.

``get_logger(__name__)`` returns a standard logger under the ``atlas`` hierarchy. ``ReportBuffer``
collects warnings/errors emitted while it is active so an operator can replay them through
``self.report()`` without the core ever knowing about operators. ``log_once`` keeps handlers from
flooding the console with the same failure every frame. ``echo`` shows progress records on the
console for one long job (a ``verbose=True`` call) when the application configured no logging.
"""

from __future__ import annotations

import logging
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["ReportBuffer", "capture_reports", "echo", "get_logger", "log_once", "reset_log_once"]

_ROOT = "atlas"


def get_logger(name: str | None = None) -> logging.Logger:
    if not name:
        return logging.getLogger(_ROOT)
    short = name.split("atlas_addon.", 1)[-1] if "atlas_addon" in name else name
    return logging.getLogger(f"{_ROOT}.{short}")


class ReportBuffer(logging.Handler):
    """Logging handler that stores (level name, message) pairs for ``Operator.report``."""

    def __init__(self, level: int = logging.WARNING):
        super().__init__(level)
        self.records: list[tuple[str, str]] = []

    def emit(self, record: logging.LogRecord) -> None:
        kind = (
            "ERROR" if record.levelno >= logging.ERROR else "WARNING" if record.levelno >= logging.WARNING else "INFO"
        )
        self.records.append((kind, record.getMessage()))


@contextmanager
def capture_reports(level: int = logging.WARNING) -> Iterator[ReportBuffer]:
    buf = ReportBuffer(level)
    root = logging.getLogger(_ROOT)
    root.addHandler(buf)
    try:
        yield buf
    finally:
        root.removeHandler(buf)


@contextmanager
def echo(level: int = logging.INFO, stream=None) -> Iterator[None]:
    """While active, records of the ``atlas`` loggers at ``level`` and above are printed to ``stream``
    (stdout) — unless the application configured logging itself (a handler on the root or the
    ``atlas`` logger), which then decides what is shown."""
    root = logging.getLogger(_ROOT)
    if logging.getLogger().handlers or any(not isinstance(h, ReportBuffer) for h in root.handlers):
        yield
        return
    handler = logging.StreamHandler(stream or sys.stdout)
    handler.setFormatter(logging.Formatter("[atlas] %(message)s"))
    handler.setLevel(level)
    old = root.level
    root.addHandler(handler)
    if root.getEffectiveLevel() > level:
        root.setLevel(level)
    try:
        yield
    finally:
        root.removeHandler(handler)
        root.setLevel(old)


_ONCE: set[tuple[str, str]] = set()
_ONCE_LOCK = threading.Lock()


def log_once(
    logger: logging.Logger, key: str, message: str, level: int = logging.ERROR, exc_info: bool = False
) -> bool:
    """Log ``message`` only the first time ``key`` is seen for this logger. Returns True if logged."""
    k = (logger.name, key)
    with _ONCE_LOCK:
        if k in _ONCE:
            return False
        _ONCE.add(k)
    logger.log(level, message, exc_info=exc_info)
    return True


def reset_log_once(prefix: str = "") -> None:
    with _ONCE_LOCK:
        for k in [k for k in _ONCE if k[1].startswith(prefix)]:
            _ONCE.discard(k)
