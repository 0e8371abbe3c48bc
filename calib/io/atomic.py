"""Write-then-rename, so an output file is either complete or absent.

Every writer in :mod:`calib.io` writes to a temporary file in the target's
folder (same file system, so the rename is atomic) and ``os.replace``-s it
into place only when writing succeeded; on any error, or Ctrl-C, the
temporary file is removed and an existing file of that name is untouched.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from pathlib import Path
from typing import IO, Iterator

__all__ = ["atomic_open", "atomic_path"]


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` on success.

    The temporary name keeps the suffix (``.camera.tmp1a2b3c.yaml``) because
    some writers (``cv2.FileStorage``, ``mrcal.cameramodel.write``) choose the
    format from it.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> with atomic_path(d / "x.txt") as tmp:
    ...     _ = tmp.write_text("done")
    >>> (d / "x.txt").read_text(), sorted(p.name for p in d.iterdir())
    ('done', ['x.txt'])
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{secrets.token_hex(4)}{path.suffix}")
    try:
        yield tmp
        if not tmp.exists():
            raise OSError(f"{path}: the writer produced no file")
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", *, encoding: str | None = "utf-8") -> Iterator[IO]:
    """Open a temporary file beside `path` for writing; rename it onto `path` on success."""
    if "b" in mode:
        encoding = None
    with atomic_path(path) as tmp:
        with open(tmp, mode, encoding=encoding, newline=None if encoding is None else "\n") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
