"""Are two runs' results identical? For a change that must leave every result as it was (a refactoring).

    python benchmarks/identical_results.py BEFORE AFTER

BEFORE and AFTER are two output folders of ``rigval acceptance --out`` (their ``results/``), two folders of
``rigval track`` tables, or two single CSV files. Every CSV is compared cell for cell and every ``result.json``
key for key, except what measures the machine or names the run rather than the rig: frame rates (``fps*``
columns and ``*fps*`` keys), the computer's name, timing keys and the command line. Exit 0 when identical, 1 with the first differences.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd

#: what names the run or the machine rather than the rig's results
MACHINE = ("fps", "computer", "duration", "elapsed", "wall_s", "created", "command_line")


def _machine(name: str) -> bool:
    return any(m in name for m in MACHINE)


def _json(value):
    if isinstance(value, dict):
        return {k: _json(v) for k, v in value.items() if not _machine(k)}
    if isinstance(value, list):
        return [_json(v) for v in value]
    return value


def differences(before: Path, after: Path) -> list[str]:
    """What differs between two result files or folders (empty when identical)."""
    if before.is_file():
        pairs = [(before, after)]
    else:
        names = sorted({p.relative_to(before) for p in before.rglob("*") if p.suffix in (".csv", ".json")}
                       | {p.relative_to(after) for p in after.rglob("*") if p.suffix in (".csv", ".json")})
        pairs = [(before / n, after / n) for n in names if n.name == "result.json" or n.suffix == ".csv"]
    out = []
    for a, b in pairs:
        if not (a.exists() and b.exists()):
            out.append(f"{a if not a.exists() else b}: missing")
        elif a.suffix == ".csv":
            x, y = pd.read_csv(a), pd.read_csv(b)
            if list(x.columns) != list(y.columns) or len(x) != len(y):
                out.append(f"{a.name}: columns or rows differ ({x.shape} against {y.shape})")
                continue
            for c in (c for c in x.columns if not _machine(c)):
                same = (x[c] == y[c]) | (x[c].isna() & y[c].isna())
                if not same.all():
                    i = int((~same).to_numpy().argmax())
                    out.append(f"{a}: column {c}, row {i}: {x[c].iloc[i]!r} against {y[c].iloc[i]!r}")
        elif (json.dumps(_json(json.loads(a.read_text())), sort_keys=True)
              != json.dumps(_json(json.loads(b.read_text())), sort_keys=True)):
            out.append(f"{a}: differs")
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    before, after = (Path(p) / "results" if (Path(p) / "results").is_dir() else Path(p) for p in argv)
    missing = [str(p) for p in (before, after) if not p.exists()]
    if missing:
        print(f"no such file or folder: {', '.join(missing)}", file=sys.stderr)
        return 2
    found = differences(before, after)
    for line in found[:20]:
        print(line)
    print("identical" if not found else f"{len(found)} differences")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
