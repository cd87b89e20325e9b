"""``granpde cases``: the shipped cases (package data); ``--copy DIR`` copies them out to edit."""

from __future__ import annotations

import shutil
from pathlib import Path

from ..case import SHIPPED_CASES, shipped_cases
from ..parameters import CaseError


def describe(path: Path) -> str:
    """The first comment line of a case file (its one-line description)."""
    for line in path.read_text().splitlines():
        line = line.strip()
        if line.startswith("#"):
            return line.lstrip("#").strip()
        if line:
            break
    return ""


def cmd_cases(args) -> int:
    cases = shipped_cases()
    if args.copy:
        dest = Path(args.copy)
        copied, kept = 0, []
        for name, src in cases.items():
            target = dest / src.relative_to(SHIPPED_CASES)
            if target.exists() and not args.overwrite:
                kept.append(name)
                continue
            try:
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(src, target)
            except OSError as err:
                raise CaseError(f"--copy: cannot write {target} ({err.strerror})") from None
            copied += 1
        print(f"copied {copied} case files to {dest}" + (f"; kept {len(kept)} existing (--overwrite replaces them)" if kept else ""))
        return 0
    width = max(len(n) for n in cases)
    for name, path in cases.items():
        print(f"{name:{width}s}  {describe(path)}")
    print(f"({len(cases)} cases in {SHIPPED_CASES}; run one with `granpde run NAME`, copy them with `granpde cases --copy DIR`)")
    return 0


def add_parser(sub):
    p = sub.add_parser("cases", help="list the shipped cases (granpde run NAME runs one); --copy DIR copies them out")
    p.add_argument("--copy", metavar="DIR", help="copy every shipped case file into DIR (keeps the sub-folders)")
    p.add_argument("--overwrite", action="store_true", help="with --copy: replace files that exist")
    p.set_defaults(func=cmd_cases)
