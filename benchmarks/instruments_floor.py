"""The hysteresis floor for the measured criterion with instruments, chosen on the tuning grids' training
scenarios, not on the evaluation (docs/nonidealities.md, "Instruments"): the realarm configs with the training
reference (other frequencies, a phase) and payloads (0 -> 4 -> 2 kg), instruments at the reference, and white noise
of sigma on the measured q and 10 sigma on q-dot (seeds 0..2).  The rule: the smallest floor of FLOORS with which
every change is re-identified within 0.5 s on every seed at sigma = 1e-4 rad.  Run:
``python benchmarks/instruments_floor.py [ur5|panda]``."""

from __future__ import annotations

import sys

import numpy as np

from hsmc import Scenario
from hsmc.study.compare import reidentification

FLOORS = (0.0, 0.1, 0.3, 1.0)  # N m, controller.supervisor.hysteresis_floor
OMEGA = {"ur5": [0.7, 1.1, 0.9, 1.3, 1.4, 0.8], "panda": [0.7, 1.1, 0.9, 1.3, 1.4, 0.8, 1.0]}


def scan(arm, sigma, floor, seeds):
    train = [f"reference.omega={OMEGA[arm]}", "reference.phase=0.6", "events.0.theta=[4.0]", "events.1.theta=[2.0]"]
    rows = []
    for seed in seeds:
        sc = Scenario.from_toml(f"configs/{arm}_payload_realarm.toml", settings=train + [
            f"simulation.noise.q={sigma}", f"simulation.noise.dq={10 * sigma}", f"simulation.noise.seed={seed}",
            "controller.criterion.instruments=reference", f"controller.supervisor.hysteresis_floor={floor}"])
        tr = sc.run()
        w = sc.metrics(tr)["windows"]
        re = [np.inf if r["seconds"] is None else r["seconds"] for r in reidentification(sc, tr)]
        rows.append([w["after_pickup"]["rms_error"], w["after_drop"]["rms_error"], *re])
    return np.array(rows)


def main(arm):
    print(f"\n{arm}: the hybrid with instruments on the training scenario; RMS error (rad) from 1 s after the "
          f"pick-up / the drop, re-identification (mean, and the worst seed)\n")
    print("| sigma (rad) | floor (N m) | RMS | re-identifies | worst |")
    print("|---|---|---|---|---|")
    chosen = None
    for sigma in (0.0, 3e-5, 1e-4):
        for floor in FLOORS:
            r = scan(arm, sigma, floor, range(3) if sigma else [0])
            m, worst = r.mean(axis=0), r[:, 2:].max()
            print(f"| {sigma:g} | {floor:g} | {m[0]:.3g} / {m[1]:.3g} | {m[2]:.2f} s / {m[3]:.2f} s | {worst:.2f} s |",
                  flush=True)
            if sigma == 1e-4 and chosen is None and worst <= 0.5:
                chosen = floor
    print(f"\nthe rule's choice: hysteresis_floor = {chosen}")


if __name__ == "__main__":
    for a in sys.argv[1:] or ["ur5", "panda"]:
        main(a)
