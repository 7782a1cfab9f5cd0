"""Folders a writer killed mid-write left behind, found by the process that made them.

A writer names its temporary folder ``{prefix}{host}-{pid}-{random}``; a later writer on the
same host removes each such folder whose process is gone. A folder of a live process, of
another host or of another user's process is kept.
"""

from __future__ import annotations

import os
import re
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
    # tempfile's random suffixes hold no "-", so host "vm" never reads host "vm-12"'s folders
    name = re.compile(re.escape(f"{prefix}{host}-") + r"(\d+)-[a-z0-9_]+")
    removed = []
    for folder in Path(base).glob(f"{prefix}{host}-*"):
        found = name.fullmatch(folder.name)
        if found is None or folder.is_symlink() or not folder.is_dir():
            continue
        try:
            os.kill(int(found.group(1)), 0)
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
            removed.append(folder)
        except OSError:
            pass  # another user's process: alive
    return removed
