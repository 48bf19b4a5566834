"""Atomic file replacement shared by every writer of user-visible files (stdlib only).

A writer fills a temporary sibling of the target and renames it into place, so a reader (a resumed
batch, an importer, a second shard worker) never sees half a file. The temporary name is unique per
call: shard workers started together all write ``batch.json``, and with one shared ``.part`` name
one worker renamed away the file another was about to rename (``FileNotFoundError`` in CI). Same
directory as the target, so the rename never crosses a file system.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success rename it over ``path``.

    On any error the temporary file is removed and ``path`` is left as it was."""
    path = Path(path)
    tmp = path.with_name(f"{path.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.part")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
