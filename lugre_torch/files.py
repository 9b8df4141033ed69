"""Outputs that are never half-written: each file is written under a temporary name, then renamed.

A kill, a full disk or an error while writing leaves the previous file (or none), never a truncated
one; the temporary name carries the process id, so two writers into one directory do not collide.
"""
from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


@contextmanager
def atomic(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path``; renamed onto ``path`` when the block succeeds, removed if it fails."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path: Path, text: str) -> None:
    """``path.write_text(text)``, atomically."""
    with atomic(path) as tmp:
        tmp.write_text(text)


def save_figure(fig, path: Path, **kwargs) -> None:
    """``fig.savefig(path)``, atomically (the format from the final name's suffix)."""
    with atomic(path) as tmp:
        fig.savefig(tmp, format=Path(path).suffix.lstrip(".") or "png", **kwargs)


JOB_ERROR = "error.json"  # a failed sweep job's marker, in its own job directory: {"job", "overrides", "error", "code"}
