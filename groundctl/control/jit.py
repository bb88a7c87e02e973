"""One source, two runtimes: the library calls its kernels as numpy code, and the
simulator's numba loops call the same source compiled (``compiled``).

A kernel is a pure function of floats (or broadcastable arrays) built from arithmetic
and :mod:`math` only, so numba's nopython mode accepts it unchanged.

Numba's disk cache is keyed on a function's own source file, while a compiled kernel
freezes in the globals it reads from other modules (the inner loop's state layout, read
by the simulator's loop): change one and the other's cache runs stale machine code. So
the cache lives in a folder named after a fingerprint of every source file of both
packages; any change recompiles (once, about 15 s), and older folders are removed.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any, TypeVar, cast

import numba

F = TypeVar("F", bound=Callable[..., Any])
PACKAGES = ("groundctl", "sim_bridge", "labspec")


def source_fingerprint(root: Path) -> str:
    """A hash of every ``.py`` file of :data:`PACKAGES` under ``root``."""
    digest = hashlib.sha256()
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


@cache
def _use_fingerprinted_cache() -> None:
    """Point numba at this source tree's cache folder, once, before the first kernel is
    compiled (so importing the module for its numpy kernels touches no files)."""
    root = Path(__file__).resolve().parents[2]
    base = Path(os.environ.get("NUMBA_CACHE_DIR") or root / "groundctl" / "__pycache__" / "numba")
    folder = base / source_fingerprint(root)
    if not folder.is_dir():
        if base.is_dir():
            for old in base.iterdir():
                if old.is_dir() and len(old.name) == 16:
                    shutil.rmtree(old, ignore_errors=True)
        folder.mkdir(parents=True, exist_ok=True)
    numba.config.CACHE_DIR = str(folder)  # type: ignore[attr-defined]  # set by numba at import


@cache
def _compile(fn: Callable[..., Any]) -> Callable[..., Any]:
    _use_fingerprinted_cache()
    return cast(Callable[..., Any], numba.njit(cache=True, nogil=True)(fn))


def compiled(fn: F) -> F:
    """The numba-compiled (nopython, disk-cached) version of the kernel ``fn``."""
    return cast(F, _compile(fn))
