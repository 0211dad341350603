"""Which shipped results today's code would still write the same way.

Every JSON under ``experiments/results/`` with a provenance block is one of:
  current — every package file its code used (``code_files``) is unchanged today;
  changed — some of them changed since (listed);
  no file list — written before provenance recorded its files: only the commit is known, so the
    status is whether ``mjx_chop/`` changed at all since that commit (git).
Run: .venv/bin/python experiments/results_status.py [--changed]  (or ``make results-status``;
``--changed``: only what is not current). Prints a table; writes nothing.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import subprocess

from mjx_chop.io import REPO_ROOT, changed_code

RESULTS = os.path.join(REPO_ROOT, "experiments", "results")


def commits_touching_package_since(commit: str) -> int | None:
    """Commits since ``commit`` that changed ``mjx_chop/`` (None: no commit, or git does not know it)."""
    if not commit:  # "..HEAD" would count nothing and read as "unchanged"
        return None
    out = subprocess.run(["git", "rev-list", "--count", f"{commit}..HEAD", "--", "mjx_chop/"], cwd=REPO_ROOT,
                         capture_output=True, text=True)
    return int(out.stdout) if out.returncode == 0 and out.stdout.strip() else None


def status(record: dict) -> tuple[str, str]:
    """(status, detail) of one result's provenance record."""
    changed = changed_code(record)
    if changed is None:
        n = commits_touching_package_since(record.get("commit", ""))
        if n is None:
            return "no file list", "commit unknown to this checkout"
        return ("no file list", f"mjx_chop/ changed in {n} commits since" if n else "mjx_chop/ unchanged since")
    if not changed:
        return "current", f"{len(record['code_files'])} files unchanged"
    shown = ", ".join(c.removeprefix("mjx_chop/") for c in changed[:4]) + (" …" if len(changed) > 4 else "")
    return "changed", f"{len(changed)} of {len(record['code_files'])} files: {shown}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--changed", action="store_true", help="list only the results that are not current")
    args = parser.parse_args()
    for path in sorted(glob.glob(os.path.join(RESULTS, "**", "*.json"), recursive=True)):
        with open(path) as f:
            record = json.load(f)
        prov = record.get("provenance") if isinstance(record, dict) else None
        rel = os.path.relpath(path, RESULTS)
        if not isinstance(prov, dict):
            print(f"{rel:58s} no provenance")
            continue
        state, detail = status(prov)
        if args.changed and state == "current":
            continue
        print(f"{rel:58s} {prov.get('commit', '')[:7]:7s}  {state:12s} {detail}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
