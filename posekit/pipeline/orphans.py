"""Folders a writer killed mid-write left behind, found by the process that made them.

A writer names its temporary folder ``{prefix}{host}-{pid}-{random}``; a later writer on the
same host removes each such folder whose process is gone. A folder of a live process, of
another host or of another user's process is kept.
"""

from __future__ import annotations

import os
import shutil
import socket
from pathlib import Path

__all__ = ["owner_tag", "remove_orphans"]


def owner_tag() -> str:
    """``{host}-{pid}`` of this process, the part of a temporary folder's name that says
    whose it is."""
    return f"{socket.gethostname()}-{os.getpid()}"


def remove_orphans(base: Path, prefix: str) -> list[Path]:
    """Remove the folders in ``base`` named ``{prefix}{host}-{pid}-...`` for this host whose
    process is gone; symlinks and files of that name are left alone.

    :return: the folders removed
    """
    host = socket.gethostname()
    removed = []
    for folder in Path(base).glob(f"{prefix}{host}-*"):
        pid = folder.name[len(f"{prefix}{host}-") :].split("-", 1)[0]
        if folder.is_symlink() or not folder.is_dir() or not pid.isdigit():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
            removed.append(folder)
        except OSError:
            pass  # another user's process: alive
    return removed
