"""numba's on-disk kernel cache, kept in step with every kernel's sources.

numba keys a cached kernel by the contents of the kernel's own source file only. Our kernels
inline kernels of other modules (the daemon's per-sample kernel runs the smoothing, the
projection and the kinematics; the fitter runs the kinematics' chain), so after an edit, a
``git pull`` or an upgrade that changes only an inlined module, the caller's cache would still
load and run the old machine code, with no error; and numba freezes the value of every global a
kernel reads into its machine code, so a changed constant in another module is as stale.
:func:`guard_kernel_cache` runs once per process, before any kernel is called (each kernel
module calls it when it is imported): it fingerprints all kernel modules and the modules whose
constants they read together and, when the fingerprint differs from the one stored beside the
caches (or none is stored), deletes this package's cached kernels, so numba compiles them
again on first use (``vhand warmup`` does it ahead), and stores the new one.

Where numba puts the caches (numba.core.caching's locators): ``$NUMBA_CACHE_DIR/<dir>_<sha1 of
the source directory's absolute path>`` when that variable is set, else ``__pycache__`` next to
the sources. A read-only install falls back to numba's per-user cache, which this guard does
not reach; there the fingerprint cannot be stored either, and the guard does nothing.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
from collections.abc import Sequence
from pathlib import Path

log = logging.getLogger(__name__)

PACKAGE_DIR = Path(__file__).resolve().parent

# every module that defines numba kernels (tests/test_kernel_cache.py checks the list against the
# package's sources, so a new kernel module cannot be left out)
KERNEL_MODULES = (
    "constraints/nearest_feasible.py",
    "daemon/sample_kernel.py",
    "fitting/levenberg_marquardt.py",
    "model/kinematics.py",
    "model/rotation_kernels.py",
    "recorder/pixel_packing.py",
    "smoothing/one_euro.py",
    "vision/fitting.py",
    "vision/fusion.py",
    "vision/landmarks.py",
)
# modules whose constants the kernels read: numba freezes a global's value into the machine
# code, so a changed index or sign there is as stale as a changed kernel (the test checks that
# every package module a kernel module imports is a kernel module, one of these, or one of
# NO_KERNEL_CONSTANTS)
CONSTANT_MODULES = (
    "constraints/engine.py",
    "model/dofs.py",
    "model/skeleton.py",
)
# imported by kernel modules for classes, errors and helpers that no kernel reads
NO_KERNEL_CONSTANTS = (
    "errors.py",
    "fitting/keypoints.py",
    "fitting/pose_prior.py",
    "kernel_cache.py",
    "model/pose.py",
    "vision/placement.py",
    "wire/__init__.py",
)
FINGERPRINT_FILE = "vhand-kernels.sha256"
_CACHE_SUFFIXES = (".nbi", ".nbc")


def cache_dir_for(source: Path, numba_cache_dir: str | None) -> Path:
    """The directory numba caches ``source``'s kernels in (numba's in-tree locator, or its
    user-provided one when ``numba_cache_dir`` is set)."""
    directory = os.path.dirname(os.path.abspath(source))
    if numba_cache_dir:
        hashed = hashlib.sha1(directory.encode()).hexdigest()
        return Path(numba_cache_dir) / f"{os.path.basename(directory)}_{hashed}"
    return Path(directory) / "__pycache__"


def sources_fingerprint(sources: Sequence[Path]) -> str:
    """One SHA-256 over the kernel modules' names and contents."""
    digest = hashlib.sha256()
    for source in sources:
        digest.update(str(source.name).encode() + b"\0" + source.read_bytes() + b"\0")
    return digest.hexdigest()


def invalidate_stale_caches(
    sources: Sequence[Path], numba_cache_dir: str | None, constants: Sequence[Path] = ()
) -> list[Path]:
    """Delete the cached kernels of ``sources`` unless the stored fingerprint matches theirs and
    ``constants``' (modules the kernels read constants from); store the current one. Returns the
    files deleted (none when the caches are current)."""
    fingerprint = sources_fingerprint([*sources, *constants])
    stamp = cache_dir_for(sources[0], numba_cache_dir) / FINGERPRINT_FILE
    try:
        if stamp.read_text().strip() == fingerprint:
            return []
    except OSError:
        pass  # no fingerprint yet: caches from before the guard may be stale too
    removed: list[Path] = []
    for source in sources:
        directory = cache_dir_for(source, numba_cache_dir)
        if not directory.is_dir():
            continue
        for cached in directory.glob(f"{source.stem}.*"):
            if cached.suffix in _CACHE_SUFFIXES:
                try:
                    cached.unlink()
                    removed.append(cached)
                except FileNotFoundError:
                    pass  # another process cleared it first
    try:
        stamp.parent.mkdir(parents=True, exist_ok=True)
        partial = stamp.with_name(f"{stamp.name}.{os.getpid()}")
        partial.write_text(fingerprint + "\n")
        partial.replace(stamp)  # atomic: a process starting meanwhile reads old or new
    except OSError as exc:
        log.debug("kernel cache fingerprint not stored (%s): %s", stamp, exc)
    if removed:
        log.info("kernel sources changed: %d cached kernel files cleared", len(removed))
    return removed


@functools.cache
def guard_kernel_cache() -> None:
    """Once per process: clear this package's cached kernels if any kernel source changed."""
    sources = [PACKAGE_DIR / name for name in KERNEL_MODULES]
    constants = [PACKAGE_DIR / name for name in CONSTANT_MODULES]
    try:
        invalidate_stale_caches(sources, os.environ.get("NUMBA_CACHE_DIR") or None, constants)
    except OSError as exc:  # a cache we cannot read or clear: numba's own checks still apply
        log.debug("kernel cache check skipped: %s", exc)
