"""Fresh compiled code: one digest guard for every numba kernel of the project.

numba keys a cached function on its own source file only, yet a compiled function carries the
code of every function it calls or inlines from other files: after an edit of
`plant/encoder.py`, `plant.model.read_encoder` would still load the old encoder from its cache
and a run would test stale physics. So the project keeps one digest of all the sources its
kernels are built from (`KERNEL_PACKAGES`), beside numba's cache files; when it changes, the
cache entries of those sources are deleted before anything is compiled or loaded, and numba
rebuilds them from the sources as they are.

Each kernel package calls `guard()` from its `__init__`, which Python runs before any of its
modules (and their `@njit(cache=True)` decorators); the work is done once per process.
"""

from __future__ import annotations

import hashlib
import importlib.util
import re
from functools import cache
from pathlib import Path

KERNEL_PACKAGES = ("lvvactl.plant", "lvvactl.controller", "lvvactl.hil", "lvvactl.identify")
ROOTS = ("lvvactl", "lvvactl.plant", "lvvactl.hil")  # where the tree's folders install
STAMP = "lvvactl-kernels.sha256"
_IMPORT = re.compile(r"^[ \t]*(?:from[ \t]+(lvvactl[\w.]*)[ \t]+import[ \t]+(\([^)]*\)|[^\n]*)|"
                     r"import[ \t]+(lvvactl[\w.]*))", re.M)


def _package_dir(name: str) -> Path | None:
    spec = importlib.util.find_spec(name)
    locations = list(spec.submodule_search_locations or []) if spec else []
    return Path(locations[0]) if locations else None


def _module_file(name: str, roots: dict[str, Path]) -> Path | None:
    root = max((r for r in roots if name == r or name.startswith(r + ".")), key=len, default=None)
    if root is None:
        return None
    rel = name[len(root):].lstrip(".").split(".") if name != root else []
    base = roots[root].joinpath(*rel)
    for p in (base.with_suffix(".py"), base / "__init__.py"):
        if p.is_file():
            return p
    return None


def kernel_sources() -> list[Path]:
    """The files compiled code can be built from: every file of the kernel packages that
    compiles something (`njit`), and every lvvactl module those import, transitively (their
    constants are frozen into the compiled code too). Other files can change freely."""
    roots = {r: d for r in ROOTS if (d := _package_dir(r)) is not None}
    todo = [p for name in KERNEL_PACKAGES if (d := _package_dir(name)) is not None
            for p in sorted(d.rglob("*.py")) if "njit" in p.read_text()]
    seen: set[Path] = set()
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen.add(p)
        for m in _IMPORT.finditer(p.read_text()):
            names = [m.group(1) or m.group(3)]
            if m.group(2):  # `from lvvactl.hil import cycles, inprocess` may name modules
                listed = m.group(2).split("#")[0].strip("() \n")
                names += [f"{m.group(1)}.{n.split()[0]}" for n in listed.split(",") if n.strip()]
            for name in names:
                f = _module_file(name, roots)
                if f is not None and f not in seen:
                    todo.append(f)
    return sorted(seen)


def source_digest(sources: list[Path]) -> str:
    h = hashlib.sha256()
    for p in sources:
        h.update(str(p).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def _cache_dir(source: Path) -> Path | None:
    """Where numba caches the functions of `source` (its own locators decide)."""
    from numba.core import caching

    impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl  # renamed in numba 0.6x

    def probe() -> None:  # a stand-in function "defined" in `source`
        pass

    for cls in impl._locator_classes:
        try:
            loc = cls.from_function(probe, str(source))
        except Exception:  # noqa: BLE001  (a locator that does not apply to this file)
            loc = None
        if loc is not None:
            return Path(loc.get_cache_path())
    return None


@cache
def guard() -> str:
    """Flush the cached kernels built from sources that changed since they were cached;
    returns the digest of the sources now."""
    sources = kernel_sources()
    digest = source_digest(sources)
    by_dir: dict[Path, list[Path]] = {}
    cache_of: dict[Path, Path | None] = {}
    for src in sources:  # numba caches by the source's folder: ask once a folder
        if src.parent not in cache_of:
            cache_of[src.parent] = _cache_dir(src)
        if (folder := cache_of[src.parent]) is not None:
            by_dir.setdefault(folder, []).append(src)
    for folder, srcs in by_dir.items():
        stamp = folder / STAMP
        try:
            if stamp.exists() and stamp.read_text() == digest:
                continue
            for src in srcs:
                for f in (*folder.glob(f"{src.stem}.*.nbi"), *folder.glob(f"{src.stem}.*.nbc")):
                    f.unlink(missing_ok=True)
            stamp.write_text(digest)
        except OSError:  # read-only: numba then cannot write a cache there either
            continue
    return digest


def signatures() -> dict[str, int]:
    """How many compiled versions (one per argument types) each of the project's loaded
    kernels holds now: taken as a node declares itself ready, and again at its end, it says
    what the run had to compile or load from the cache after the warm-up (`compiled_since`).
    A kernel met first in the loop stalls it for milliseconds (loaded from the cache) or
    seconds (a cold cache compiles: the first real-time run on a fresh clone latched a fault
    so, issue 23)."""
    import sys

    out: dict[str, int] = {}
    for name, mod in list(sys.modules.items()):
        if not name.startswith("lvvactl") or mod is None:
            continue
        for attr, obj in list(vars(mod).items()):
            if hasattr(obj, "py_func") and hasattr(obj, "signatures"):
                out[f"{name}.{attr}"] = len(obj.signatures)
    return out


def compiled_since(before: dict[str, int]) -> list[str]:
    """The kernels that gained a compiled version since `before` (`signatures()`)."""
    return sorted(k for k, n in signatures().items() if n > before.get(k, 0))
