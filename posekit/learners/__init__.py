"""How a default-reward expert is trained: one learner per algorithm, one module each.

A learner is registered by defining it: a module of this package that defines a subclass of
:class:`Learner` with an ``algo`` is imported here by discovery, and the class registers
itself in :data:`LEARNERS`, where :func:`learner` finds it. An expert node's code version
covers only the learner its ``algo`` names (:data:`posekit.pipeline.codeversion.REGISTRIES`), so
editing one algorithm's module re-keys no expert trained by another.

Example:
    >>> learner("ppo").algo
    'ppo'
"""

import importlib
import pkgutil

from posekit.learners.base import LEARNERS, Learner, learner

for _module in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_module.name}")

__all__ = ["LEARNERS", "Learner", "learner"]
