"""What bounds the issue-16 ratio (docs/comparison.md, "What bounds the ratio"): on the UR5 and
Panda targets with friction in the model, adaptive SMC against the hybrid controller with the
measured criterion, the same hybrid with the oracle criterion (it knows the payload at each
change: the best identification there is) and, on the UR5, the same law with the plant's
parameters (the oracle's payload, the plant's friction tables, no adaptation).  RMS error in
the scenario's windows (from 1 s after each change), in the first second after each change and
over the whole interval after each change (from the change to the next, or to the end).
Run: ``python benchmarks/target_bound.py [ur5|panda]``."""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

from hsmc import Scenario
from hsmc.sim.nonideal import Friction
from hsmc.study.compare import reidentification
from hsmc.study.config import apply_settings

ROOT = Path(__file__).resolve().parents[1]
TARGET = {
    "ur5": ["simulation.control_period=0.002", "simulation.dt=0.0005", "plant.timing.delay=1",
            "plant.sensors.encoder_counts=262144", "plant.sensors.velocity=difference",
            "plant.sensors.velocity_cutoff=50.0", "plant.friction.preset=ur_residual"],
    "panda": ["plant.actuator.rate_limit=1000.0", "plant.timing.delay=1", "plant.sensors.encoder_counts=262144",
              "plant.sensors.velocity=difference", "plant.sensors.velocity_cutoff=100.0",
              "plant.friction.preset=panda_gaz2019"],
}
MODEL_FRICTION = ["controller.friction.epsilon=0.05"]  # docs/method.md section 11, its defaults
WINDOWS = {"after_pickup": [6.0, 12.0], "after_drop": [13.0, 20.0], "pickup_1s": [5.0, 6.0], "drop_1s": [12.0, 13.0],
           "pickup_all": [5.0, 12.0], "drop_all": [12.0, 20.0]}


def oracle_of(config: Path) -> dict:
    """The shipped config with the oracle criterion: the measured criterion's settings and the
    re-evaluation (which re-evaluates the measured monitor) removed."""
    raw = tomllib.loads(config.read_text())
    ctrl = raw["controller"]
    ctrl["criterion"] = {"kind": "oracle"}
    for key in ("reevaluate", "hysteresis", "switch_discount"):
        ctrl["supervisor"].pop(key, None)
    raw["name"] += "_oracle"
    return raw


def scenarios(which: str):
    config = ROOT / "configs" / f"{which}_payload.toml"
    sets = TARGET[which] + MODEL_FRICTION
    hybrid = Scenario.from_toml(config, settings=sets)
    oracle = Scenario.from_dict(apply_settings(oracle_of(config), sets), config.parent)
    rows = [("adaptive SMC, same parameterisation", hybrid.baseline(), False),
            ("hybrid, measured criterion (shipped)", hybrid, True),
            ("hybrid, measured criterion, rho = 20 /s, by least squares",
             Scenario.from_toml(ROOT / "configs" / f"{which}_payload_realarm.toml",
                                settings=["controller.criterion.instruments=none"]), True),
            ("hybrid, measured criterion, rho = 20 /s, instruments (the realarm config)",
             Scenario.from_toml(ROOT / "configs" / f"{which}_payload_realarm.toml"), True),
            ("hybrid, oracle criterion", oracle, True)]
    if which == "ur5":  # the plant's friction is viscous + Coulomb: the model can hold it exactly
        fv, fc = Friction.preset("ur_residual", 6).tables(6)[:2]
        vec = lambda v: "[" + ", ".join(repr(float(x)) for x in v) + "]"
        exact = Scenario.from_dict(apply_settings(oracle_of(config), sets + [
            f"controller.friction.viscous0={vec(fv)}", f"controller.friction.coulomb0={vec(fc)}",
            "controller.adapt=false"]), config.parent)
        rows.append(("the same law with the plant's parameters (oracle payload, plant friction, no adaptation)",
                     exact, False))
    return rows


def main(which: str) -> None:
    print(f"\n{which}, issue-16 target with friction in the model: RMS error (rad) after the pick-up / after the drop\n")
    print("| controller | windows from 1 s after each change | ratio (adaptive SMC / row) | first second after each change "
          "| ratio | whole interval after each change | ratio | re-identifies |")
    print("|---|---|---|---|---|---|---|---|")
    base = None
    for label, sc, reid in scenarios(which):
        sc = sc.with_overrides({"metrics.windows": WINDOWS})
        tr = sc.run(raise_on_divergence=False)
        w = sc.metrics(tr)["windows"]
        r = [w[k]["rms_error"] for k in ("after_pickup", "after_drop", "pickup_1s", "drop_1s", "pickup_all",
                                                    "drop_all")]
        base = base or r
        re = " / ".join("never" if x["seconds"] is None else f"{x['seconds']:.2f} s"
                        for x in reidentification(sc, tr)) if reid else "-"
        print(f"| {label} | {r[0]:.3g} / {r[1]:.3g} | {base[0] / r[0]:.2g}x / {base[1] / r[1]:.2g}x | "
              f"{r[2]:.3g} / {r[3]:.3g} | {base[2] / r[2]:.2g}x / {base[3] / r[3]:.2g}x | "
              f"{r[4]:.3g} / {r[5]:.3g} | {base[4] / r[4]:.2g}x / {base[5] / r[5]:.2g}x | {re} |"
              + ("" if tr.status == "ok" else f" ({tr.status})"), flush=True)


if __name__ == "__main__":
    for w in sys.argv[1:] or ["ur5", "panda"]:
        main(w)
