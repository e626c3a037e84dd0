"""Transcendental functions that give the same bits on every x86-64 CPU.

numpy's float64 ``sin``, ``cos``, ``exp`` and ``power`` run Intel's SVML code where the CPU
has AVX-512 and glibc's libm elsewhere, and the two differ in the last bit (numpy issue
23523). The generated corpus went through them, so its bytes, and every DVC hash after
them, depended on the machine that made it: the lock made on an AVX-512 machine did not
hold on one without. These take glibc's, through :mod:`math`, one element at a time.
They serve the generator and the card meshes (a few thousand values per character), not
hot loops.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np


def _each(fn: Callable[[float], float], x) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    return np.fromiter(map(fn, a.ravel().tolist()), np.float64, count=a.size).reshape(a.shape)


def sin(x) -> np.ndarray:
    return _each(math.sin, x)


def cos(x) -> np.ndarray:
    return _each(math.cos, x)


def exp(x) -> np.ndarray:
    return _each(math.exp, x)


def power(x, p: float) -> np.ndarray:
    """``x ** p`` for x >= 0."""
    return _each(lambda v: math.pow(v, p), x)
