"""A file written off the event loop and served once: the run exports and the class archive."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from fastapi.responses import FileResponse
from starlette.background import BackgroundTask
from starlette.concurrency import run_in_threadpool


async def written_file(write: Callable[[Path], object], *, prefix: str, filename: str,
                       media_type: str) -> FileResponse:
    """``write(tmp)`` in the thread pool, then ``tmp`` served as ``filename`` and removed after
    sending (or at once if writing failed): nothing half-written is ever served."""
    fd, name = tempfile.mkstemp(prefix=prefix, suffix=Path(filename).suffix)
    os.close(fd)
    tmp = Path(name)
    try:
        await run_in_threadpool(write, tmp)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return FileResponse(tmp, media_type=media_type, filename=filename,
                        background=BackgroundTask(tmp.unlink, missing_ok=True))
