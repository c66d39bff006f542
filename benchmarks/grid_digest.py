"""A digest of a grid comparison (``hsmc compare COMPARE.toml``): one Markdown table of the
RMS error after each payload change per controller (rows) and condition (columns), the means
over the seeds, from OUT/compare.json.  Run: ``python benchmarks/grid_digest.py OUT``."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def digest(out: Path) -> str:
    d = json.loads((out / "compare.json").read_text())
    conds = [c["name"] for c in d["conditions"]]
    ctrls = [c["name"] for c in d["controllers"]]
    cell = {(c["controller"], c["condition"]): c for c in d["cells"]}
    lines = ["| controller | " + " | ".join(conds) + " |", "|---" * (len(conds) + 1) + "|"]
    for ctrl in ctrls:
        row = []
        for cond in conds:
            m = cell[(ctrl, cond)]["metrics"]
            a, b = (m.get(f"windows.{w}.rms_error", {}).get("mean") for w in ("after_pickup", "after_drop"))
            row.append("–" if a is None or b is None else f"{a:.2g} / {b:.2g}")
        lines.append(f"| {ctrl} | " + " | ".join(row) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(digest(Path(sys.argv[1])))
