"""An artifact's manifest: how it was made, written last as its commit marker."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["MANIFEST", "Manifest"]

#: the manifest's file name in an artifact's folder
MANIFEST = "manifest.json"


@dataclass(frozen=True)
class Manifest:
    """How an artifact was made. Parsed from JSON, never evaluated."""

    stage: str
    key: str
    data: dict[str, Any]

    @property
    def files(self) -> dict[str, dict[str, Any]]:
        return self.data.get("files", {})

    @property
    def params(self) -> dict[str, Any]:
        return self.data.get("params", {})

    @property
    def inputs(self) -> dict[str, str]:
        return self.data.get("inputs", {})

    @property
    def summary(self) -> dict[str, Any]:
        return self.data.get("summary", {})
