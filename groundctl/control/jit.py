"""One source, two runtimes: the library calls its kernels as numpy code, and the
simulator's numba loops call the same source compiled (``compiled``).

A kernel is a pure function of floats (or broadcastable arrays) built from arithmetic
and :mod:`math` only, so numba's nopython mode accepts it unchanged.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from typing import Any, TypeVar, cast

import numba

F = TypeVar("F", bound=Callable[..., Any])


@cache
def _compile(fn: Callable[..., Any]) -> Callable[..., Any]:
    return cast(Callable[..., Any], numba.njit(cache=True, nogil=True)(fn))


def compiled(fn: F) -> F:
    """The numba-compiled (nopython, disk-cached) version of the kernel ``fn``."""
    return cast(F, _compile(fn))
