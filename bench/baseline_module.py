"""Import a module as it was at another git revision: the ``--baseline REV`` of the benches that
time today's code against an older one in the same run (bench/constraints.py, bench/wire.py).

Not a bench itself (the Makefile's bench loop leaves this file out).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

from vhand_live.kernel_cache import KERNEL_MODULES, PACKAGE_DIR, sources_fingerprint

REPO = Path(__file__).resolve().parents[1]


def module_at(ref: str, paths: Sequence[str], name: str) -> ModuleType:
    """The first of ``paths`` (repository-relative, newest name first: files move between
    revisions) that exists at revision ``ref``, imported as module ``name`` from a file of
    its own under the temp dir.

    The file is kept across runs and written only when missing: numba keys its on-disk cache
    (the ``cache=True`` kernels) by the file's path and modification time, so the baseline's
    kernels compile on the first run only. The file's directory is named by a hash of its
    source and of this tree's kernel modules (:mod:`vhand_live.kernel_cache`'s fingerprint):
    a baseline kernel may inline one of today's (numba would not notice that one changed),
    so when any of them changes the baseline compiles afresh, beside the old copy.
    """
    for rel in paths:
        shown = subprocess.run(["git", "show", f"{ref}:{rel}"], cwd=REPO, capture_output=True)
        if shown.returncode == 0:
            break
    else:
        raise SystemExit(f"revision {ref} has none of {', '.join(paths)}")
    kernels = sources_fingerprint([PACKAGE_DIR / module for module in KERNEL_MODULES])
    key = hashlib.sha256(shown.stdout + kernels.encode()).hexdigest()[:16]
    path = Path(tempfile.gettempdir()) / f"vhand-bench-{name}-{key}" / f"{name}.py"
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(f"{path.name}.{os.getpid()}")
        partial.write_bytes(shown.stdout)
        partial.replace(path)  # atomic: a bench starting meanwhile imports all of it or none
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module
