"""``granpde cache [info | clear] [--older-than DAYS] [--dry-run] [--json]``: the kernel cache, its size, its removal.

Every closure family, scheme, boundary and solver loop that a run compiles
leaves a generated module ``granpde_<kind>_<hash>.py`` in the kernel cache
(:func:`granpde.kernels.cache_dir`: ``$GRANPDE_CACHE_DIR`` or
``~/.cache/granpde``), its bytecode, and numba's machine code for it
(``__pycache__`` beside it; under ``$NUMBA_CACHE_DIR`` when that is set, or
numba's user-wide cache when ``__pycache__`` cannot be written).  The names
hash the physics and kernel code, so after an upgrade or an edit of
granpde the old modules are never loaded again: the directory only grows
(hundreds of MB after a day of development).  ``info`` counts it; ``clear``
removes the generated modules with their machine code and bytecode, the
kernel-name memos (``granpde_rhs_memo_*.txt``), left-over temporary files
and machine code whose module is gone, all of them or only those written
more than DAYS days ago.  The next run compiles again what it needs (a
``granpde warm-up CASE`` does that part alone).  Files whose names do not
start with ``granpde_`` are never touched.  A process that has already
loaded a module keeps using it; one started after the removal regenerates
it (a remembered name whose file is gone is not used: :mod:`granpde.model`).
"""

from __future__ import annotations

import re
import time
from collections import Counter
from pathlib import Path

from ..kernels import cache_dir
from ..parameters import CaseError
from .common import add_json_argument, print_json

#: a generated module: ``granpde_<kind>_<hex hash>[_<hex hash>].py``, the kind letters (``rhs``, ``rosloop``)
#: or letters with the band's widths (``band_8_8``) or words (``test_exactpow``)
MODULE = re.compile(r"^granpde_(?P<kind>[a-z]+(?:_(?:\d{1,3}|[a-z]+))*?)(?:_[0-9a-f]{8,})+\.py$")
#: numba's index and data files and Python's bytecode of module M: ``M.<func>-<line>.py311.nbi``,
#: ``M.<func>-<line>.py311.1.nbc``, ``M.cpython-311.pyc``
COMPILED = re.compile(r"^(?P<module>granpde_[A-Za-z0-9_]+)\.(.+\.nb[ic]|cpython-\d+\.pyc)$")
#: the kernel-name memo (:func:`granpde.model.kernel_module`) and a temporary file of
#: :func:`granpde.kernels.write_atomic` left by a killed process (``granpde_X.<pid>.<thread>.tmp``)
MEMO = re.compile(r"^granpde_rhs_memo_[0-9a-f]+\.txt$")
TEMPORARY = re.compile(r"^granpde_[A-Za-z0-9_]+\.\d+\.\d+\.tmp$")


def numba_dirs(root: Path) -> list[Path]:
    """Where numba may keep the machine code of a module in ``root``, by numba's own locators.

    ``root/__pycache__`` (numba's in-tree locator), ``$NUMBA_CACHE_DIR/<subpath>`` when set, and the
    user-wide cache's ``<subpath>`` (used when ``__pycache__`` is not writable); ``<subpath>`` is numba's
    name for ``root`` (its last part and a hash of the path).
    """
    from numba.core import caching, config

    py_file = str(root / "granpde_x.py")
    subpath = caching.UserWideCacheLocator.get_suitable_cache_subpath(py_file)
    dirs = [root / "__pycache__"]
    if config.CACHE_DIR:
        dirs.append(Path(config.CACHE_DIR) / subpath)
    # the locator takes the function it caches only for its first line number: any function serves
    user_wide = caching.UserWideCacheLocator(numba_dirs, py_file).get_cache_path()
    dirs.append(Path(user_wide))
    unique = []
    for d in dirs:
        if d not in unique:
            unique.append(d)
    return unique


def inventory(root: Path | None = None, older_than_days: float | None = None, now: float | None = None) -> dict:
    """The cache's files by role, those written more than ``older_than_days`` days ago if given.

    Returns a dict: ``root``; ``modules`` (paths of generated modules), ``kinds`` (a Counter of their
    kinds), ``compiled`` (machine code and bytecode of the selected modules, and of modules that are gone),
    ``memos``, ``temporary``, ``other`` (names in ``root`` that are not granpde's, never removed),
    ``bytes`` (of the selected files), ``oldest`` and ``newest`` (modules' mtimes, s since the epoch).
    A module's age is its file's mtime: it is written when generated and rewritten only if its source changed.
    """
    root = cache_dir() if root is None else Path(root)
    now = time.time() if now is None else now
    cutoff = None if older_than_days is None else now - 86400.0 * older_than_days

    def old(path: Path) -> bool:
        try:
            return cutoff is None or path.stat().st_mtime < cutoff
        except FileNotFoundError:  # removed by another process meanwhile
            return False

    modules, memos, temporary, other, times = [], [], [], [], []
    names = set()
    for path in sorted(root.iterdir()) if root.is_dir() else []:
        if not path.is_file():
            continue
        name = path.name
        if MODULE.match(name):
            names.add(name[:-3])
            times.append(path.stat().st_mtime)
            if old(path):
                modules.append(path)
        elif MEMO.match(name):
            if old(path):
                memos.append(path)
        elif TEMPORARY.match(name):
            if old(path):
                temporary.append(path)
        elif not name.startswith("granpde_"):
            other.append(name)
    chosen = {p.name[:-3] for p in modules}
    compiled = []
    for d in numba_dirs(root):
        if not d.is_dir():
            continue
        for path in sorted(d.iterdir()):
            m = COMPILED.match(path.name)
            if m is None or not path.is_file():
                continue
            module = m.group("module")
            # machine code of a selected module goes with it; that of a module that is gone is dead
            if module in chosen or (module not in names and old(path)):
                compiled.append(path)
    kinds = Counter(MODULE.match(p.name).group("kind") for p in modules)
    selected = modules + compiled + memos + temporary
    size = 0
    for p in selected:
        try:
            size += p.stat().st_size
        except FileNotFoundError:
            pass
    return {"root": root, "modules": modules, "kinds": kinds, "compiled": compiled, "memos": memos,
            "temporary": temporary, "other": other, "bytes": size,
            "oldest": min(times) if times else None, "newest": max(times) if times else None}


def clear(inv: dict) -> int:
    """Remove the files of an :func:`inventory`; returns the number removed (files already gone are skipped)."""
    removed = 0
    for key in ("modules", "compiled", "memos", "temporary"):
        for path in inv[key]:
            try:
                path.unlink()
                removed += 1
            except FileNotFoundError:
                pass
    return removed


def _summary(inv: dict) -> dict:
    def stamp(t):
        return None if t is None else time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(t))

    return {"path": str(inv["root"]), "modules": len(inv["modules"]), "kinds": dict(sorted(inv["kinds"].items())),
            "compiled_files": len(inv["compiled"]), "memo_files": len(inv["memos"]),
            "temporary_files": len(inv["temporary"]), "bytes": inv["bytes"], "other_files": inv["other"],
            "oldest_module": stamp(inv["oldest"]), "newest_module": stamp(inv["newest"])}


def cmd_cache(args) -> int:
    if args.dry_run and args.action != "clear":
        raise CaseError("--dry-run: only with `granpde cache clear` (info removes nothing)")
    if args.older_than is not None and not (args.older_than >= 0):
        raise CaseError(f"--older-than: must be a number of days >= 0, got {args.older_than}")
    inv = inventory(older_than_days=args.older_than)
    rec = _summary(inv)
    if args.action == "clear" and not args.dry_run:
        rec["removed"] = clear(inv)
    rec["action"] = "clear (dry run)" if args.action == "clear" and args.dry_run else args.action
    if args.json:
        print_json(rec)
        return 0
    age = "" if args.older_than is None else f" written more than {args.older_than:g} days ago"
    kinds = ", ".join(f"{k} {n}" for k, n in rec["kinds"].items())
    lines = [f"kernel cache {rec['path']}",
             f"  {rec['modules']} generated modules{age}" + (f" ({kinds})" if kinds else ""),
             f"  {rec['compiled_files']} files of their machine code and bytecode, {rec['memo_files']} memo files, "
             f"{rec['temporary_files']} temporary files: {rec['bytes'] / 1e6:.1f} MB"]
    if rec["oldest_module"]:
        lines.append(f"  modules written {rec['oldest_module']} .. {rec['newest_module']} (all ages)")
    if rec["other_files"]:
        lines.append(f"  {len(rec['other_files'])} other files (not granpde's, left alone)")
    if args.action == "clear":
        if args.dry_run:
            lines.append("  dry run: nothing removed")
        else:
            lines.append(f"  removed {rec['removed']} files; the next run compiles what it needs again")
    print("\n".join(lines))
    return 0


def add_parser(sub):
    p = sub.add_parser("cache", help="the kernel cache: its size (info), and removing old generated kernels (clear)")
    p.add_argument("action", nargs="?", choices=("info", "clear"), default="info",
                   help="info (default): count and size; clear: remove generated modules, machine code, memos")
    p.add_argument("--older-than", type=float, metavar="DAYS",
                   help="only files written more than DAYS days ago (default: all)")
    p.add_argument("--dry-run", action="store_true", help="with clear: report what would be removed, remove nothing")
    add_json_argument(p, "print one JSON object (path, counts, bytes; removed)")
    p.set_defaults(func=cmd_cache)
