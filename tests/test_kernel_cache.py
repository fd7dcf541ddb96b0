"""The kernel-cache guard: a change to any kernel module clears every cached kernel, an unchanged
tree keeps them, and the guard looks where numba really writes."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

from vhand_live import kernel_cache
from vhand_live.kernel_cache import (
    CONSTANT_MODULES,
    FINGERPRINT_FILE,
    KERNEL_MODULES,
    NO_KERNEL_CONSTANTS,
    PACKAGE_DIR,
    cache_dir_for,
    invalidate_stale_caches,
)


def test_every_module_that_imports_numba_is_a_kernel_module() -> None:
    importing = {
        path.relative_to(PACKAGE_DIR).as_posix()
        for path in PACKAGE_DIR.rglob("*.py")
        if re.search(r"^import numba|^from numba", path.read_text(), re.MULTILINE)
    }
    assert importing == set(KERNEL_MODULES)


def _package_module(dotted: str) -> str:
    """``vhand_live.model.dofs`` -> ``model/dofs.py`` (a package -> its ``__init__.py``)."""
    relative = Path(*dotted.split(".")[1:])
    package = PACKAGE_DIR / relative
    return (
        relative / "__init__.py" if package.is_dir() else relative.with_suffix(".py")
    ).as_posix()


def test_every_module_a_kernel_module_imports_is_classified() -> None:
    """numba freezes the globals a kernel reads into its machine code: a module a kernel module
    imports from is a kernel module, a fingerprinted constant module, or declared to hold no
    constant a kernel reads; a new import must be put in one of the three."""
    classified = set(KERNEL_MODULES) | set(CONSTANT_MODULES) | set(NO_KERNEL_CONSTANTS)
    for name in KERNEL_MODULES:
        source = (PACKAGE_DIR / name).read_text()
        imported = set(re.findall(r"^\s*from (vhand_live[.\w]*) import", source, re.MULTILINE))
        imported |= {
            f"vhand_live.{m}"
            for m in re.findall(r"^\s*from vhand_live import (\w+)", source, re.MULTILINE)
        }
        unclassified = {_package_module(m) for m in imported} - classified
        assert not unclassified, f"{name} imports {sorted(unclassified)}"


def test_a_changed_constant_module_clears_the_kernels(tmp_path: Path) -> None:
    sources, cached = _fake_tree(tmp_path)
    constants = tmp_path / "model" / "dofs.py"
    constants.write_text("MCP_FLEX = 0\n")
    invalidate_stale_caches(sources, None, [constants])
    for path in cached:
        path.write_bytes(b"machine code")
    assert invalidate_stale_caches(sources, None, [constants]) == []
    constants.write_text("MCP_FLEX = 1  # an index a kernel has frozen in\n")
    assert sorted(invalidate_stale_caches(sources, None, [constants])) == sorted(cached)


def _fake_tree(root: Path) -> tuple[list[Path], list[Path]]:
    """Two kernel modules in two folders, each with numba-style cache files and a .pyc."""
    sources, cached = [], []
    for folder, stem in (("model", "chain"), ("daemon", "sample")):
        source = root / folder / f"{stem}.py"
        source.parent.mkdir(parents=True)
        source.write_text(f"# {stem} v1\n")
        sources.append(source)
        pycache = source.parent / "__pycache__"
        pycache.mkdir()
        for name in (f"{stem}.kernel-12.py311.nbi", f"{stem}.kernel-12.py311.1.nbc"):
            (pycache / name).write_bytes(b"machine code")
            cached.append(pycache / name)
        (pycache / f"{stem}.cpython-311.pyc").write_bytes(b"bytecode")
    return sources, cached


def test_an_inlined_module_changed_clears_every_kernel_cache_once(tmp_path: Path) -> None:
    sources, cached = _fake_tree(tmp_path)
    # the first check has no fingerprint: caches from before it may be stale, so they go
    assert sorted(invalidate_stale_caches(sources, None)) == sorted(cached)
    stamp = cache_dir_for(sources[0], None) / FINGERPRINT_FILE
    assert stamp.is_file()
    for path in cached:  # numba compiles them again
        path.write_bytes(b"machine code")
    assert invalidate_stale_caches(sources, None) == []  # nothing changed: all kept
    assert all(path.exists() for path in cached)
    sources[0].write_text("# chain v2: the inlined kernel changed\n")
    removed = invalidate_stale_caches(sources, None)
    # the caller's cache (the other module's) goes too, and only cache files go
    assert sorted(removed) == sorted(cached)
    assert all(p.exists() for p in tmp_path.rglob("*.pyc"))
    assert invalidate_stale_caches(sources, None) == []


def test_the_guard_finds_the_caches_numba_writes(tmp_path: Path) -> None:
    """A real kernel compiled under NUMBA_CACHE_DIR: its cache files are where the guard looks,
    the fingerprint is stored beside them, and a changed fingerprint clears them."""
    cache = tmp_path / "numba-cache"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    compile_one = (
        "import numpy as np\n"
        "from vhand_live.recorder.pixel_packing import rgb_into_rgba\n"
        "rgb_into_rgba(np.zeros((2, 2, 3), np.uint8), np.zeros((2, 2, 4), np.uint8), 255)\n"
    )
    subprocess.run([sys.executable, "-c", compile_one], env=env, check=True, timeout=300)
    where = cache_dir_for(PACKAGE_DIR / "recorder/pixel_packing.py", str(cache))
    written = sorted(where.glob("pixel_packing.rgb_into_rgba-*"))
    assert {path.suffix for path in written} == {".nbi", ".nbc"}
    stamp = cache_dir_for(PACKAGE_DIR / KERNEL_MODULES[0], str(cache)) / FINGERPRINT_FILE
    current = kernel_cache.sources_fingerprint(
        [PACKAGE_DIR / m for m in (*KERNEL_MODULES, *CONSTANT_MODULES)]
    )
    assert stamp.read_text().strip() == current
    stamp.write_text("a fingerprint of other sources\n")  # as after an upgrade
    subprocess.run([sys.executable, "-c", "import vhand_live.recorder.pixel_packing"],
                   env=env, check=True, timeout=300)  # fmt: skip
    assert not any(path.exists() for path in written)
    assert stamp.read_text().strip() == current
