"""Compile the engine's main specialisations before the test suite, two at a time.

``make test`` runs this first: on a cold numba cache (a fresh clone, or any edit to a
compiled source) each loop specialisation costs 60-90 s of CPU to compile.  Run here in
two processes, one per core, they compile side by side instead of one after another inside
the first tests that need them; the test workers then load them from the disk cache
(``_jit.py``).  Nothing is asserted: the tests check the numbers.

    python tests/warm_cache.py            # both groups, in two processes
    python tests/warm_cache.py two_link   # one group in this process
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

CONFIGS = Path(__file__).resolve().parents[1] / "src" / "hsmc" / "configs"


def two_link() -> None:
    """The paper's arm: the loop's two-link specialisation, the general path's entry points, metrics."""
    import hsmc
    sc = hsmc.Scenario.from_toml(CONFIGS / "fig3_alg2.toml").with_overrides(
        {"simulation.duration": 0.05, "events": [], "metrics.windows": {}})
    sc.metrics(sc.run())
    sc.run(path="general")


def chain() -> None:
    """A serial chain (the UR5): the generic loop, the chain kernels through the Python methods."""
    import hsmc
    sc = hsmc.Scenario.from_toml(CONFIGS / "ur5_payload.toml").with_overrides(
        {"simulation.duration": 0.05, "events": [], "metrics.windows": {}})
    sc.metrics(sc.run())
    sc.run(path="general")


GROUPS = {"two_link": two_link, "chain": chain}


def main(argv) -> int:
    if argv:
        for name in argv:
            GROUPS[name]()
        return 0
    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, __file__, name]) for name in GROUPS]
    codes = [p.wait() for p in procs]
    print(f"warm_cache: {', '.join(GROUPS)} in {time.perf_counter() - t0:.0f} s (exit codes {codes})", flush=True)
    return 0  # a failure here shows again, with its message, in the tests


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
