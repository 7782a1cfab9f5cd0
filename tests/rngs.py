"""Generators whose draws a test writes down."""

from __future__ import annotations

import math
from typing import cast

import numpy as np


class ScriptedRng:
    """A generator whose ``random`` draws come, in order, from a fixed list (then 0.99)."""

    def __init__(self, values):
        self.values = list(values)

    def random(self, size):
        n = math.prod(np.atleast_1d(size))
        out, self.values = self.values[:n], self.values[n:]
        return np.array(out + [0.99] * (n - len(out))).reshape(size)


def scripted(values) -> np.random.Generator:
    """A :class:`ScriptedRng` where corruptions take a generator (they only call ``random``)."""
    return cast(np.random.Generator, ScriptedRng(values))
