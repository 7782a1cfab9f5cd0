"""The distribution's layout: tasks/ and flows/ install under posekit's name, every package
folder is listed, and the console script points into posekit."""

from __future__ import annotations

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _packages_on_disk() -> set[str]:
    """Dotted names of every package folder, as installed (tasks/ as posekit.tasks, ...)."""
    mapping = PROJECT["tool"]["setuptools"]["package-dir"]
    roots = {"posekit": ROOT / "posekit"} | {name: ROOT / path for name, path in mapping.items()}
    found = set()
    for name, folder in roots.items():
        for init in folder.rglob("__init__.py"):
            relative = init.parent.relative_to(folder).parts
            found.add(".".join((name, *relative)))
    return found


def test_every_package_folder_is_installed_under_posekit():
    packages = set(PROJECT["tool"]["setuptools"]["packages"])
    assert packages == _packages_on_disk()  # a new subpackage must be listed in pyproject.toml
    assert all(p == "posekit" or p.startswith("posekit.") for p in packages)


def test_the_console_script_and_prefect_pin():
    assert PROJECT["project"]["scripts"] == {"posekit": "posekit.flows.cli:main"}
    assert "prefect>=3.9,<3.10" in PROJECT["project"]["dependencies"]
