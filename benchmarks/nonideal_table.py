"""The table of docs/nonidealities.md: the UR5 and the Panda payload scenarios under each
non-ideality, the hybrid controller (its shipped config) against adaptive SMC with the same
gains (``Scenario.baseline``); the last rows with friction in both controllers' model
(``[controller.friction]`` at its defaults, docs/method.md section 11).  Run: ``python benchmarks/nonideal_table.py [ur5|panda]``."""

from __future__ import annotations

import sys


from hsmc import Scenario
from hsmc.study.compare import reidentification

UR5 = {
    "ideal": [],
    "500 Hz (T = 2 ms, dt = 0.5 ms)": ["simulation.control_period=0.002", "simulation.dt=0.0005"],
    "1-period delay": ["plant.timing.delay=1"],
    "encoders 2^18 + 50 Hz difference": ["plant.sensors.encoder_counts=262144", "plant.sensors.velocity=difference",
                                         "plant.sensors.velocity_cutoff=50.0"],
    "actuator: URDF limits, 2 ms lag": ["plant.actuator.torque_limit=urdf", "plant.actuator.lag_ms=2.0"],
    "friction ur_residual": ["plant.friction.preset=ur_residual"],
    "all but friction (500 Hz, delay, encoders)": ["simulation.control_period=0.002", "simulation.dt=0.0005",
                                                   "plant.timing.delay=1", "plant.sensors.encoder_counts=262144",
                                                   "plant.sensors.velocity=difference",
                                                   "plant.sensors.velocity_cutoff=50.0"],
    "issue target: all + friction": ["simulation.control_period=0.002", "simulation.dt=0.0005",
                                     "plant.timing.delay=1", "plant.sensors.encoder_counts=262144",
                                     "plant.sensors.velocity=difference", "plant.sensors.velocity_cutoff=50.0",
                                     "plant.friction.preset=ur_residual"],
}
MODEL_FRICTION = ["controller.friction.epsilon=0.05"]  # docs/method.md section 11, its defaults
UR5["friction ur_residual, friction in the model"] = UR5["friction ur_residual"] + MODEL_FRICTION
UR5["issue target, friction in the model"] = UR5["issue target: all + friction"] + MODEL_FRICTION
PANDA = {
    "ideal": [],
    "Franka: 1000 N m/s, URDF limits": ["plant.actuator.rate_limit=1000.0", "plant.actuator.torque_limit=urdf"],
    "1-period delay, 1 % drops": ["plant.timing.delay=1", "plant.timing.drop_rate=0.01"],
    "encoders 2^18 + 100 Hz difference": ["plant.sensors.encoder_counts=262144", "plant.sensors.velocity=difference",
                                          "plant.sensors.velocity_cutoff=100.0"],
    "friction panda_gaz2019": ["plant.friction.preset=panda_gaz2019"],
    "issue target: all + friction": ["plant.actuator.rate_limit=1000.0", "plant.timing.delay=1",
                                     "plant.sensors.encoder_counts=262144", "plant.sensors.velocity=difference",
                                     "plant.sensors.velocity_cutoff=100.0", "plant.friction.preset=panda_gaz2019"],
}
PANDA["friction panda_gaz2019, friction in the model"] = PANDA["friction panda_gaz2019"] + MODEL_FRICTION
PANDA["issue target, friction in the model"] = PANDA["issue target: all + friction"] + MODEL_FRICTION
# the criterion's memory 1/rho at the auto-tune's choice rho = 20 /s (configs/compare/ur5_tuned.toml, panda_tuned.toml:
# chosen on their training scenarios), the rest as shipped; then also every gain at the tuned grids' choices
RHO20 = ["controller.criterion.forgetting=20.0"]
TUNED = {"ur5": ["controller.gamma=8.0", "controller.criterion.regularization=0.0025",
                 "controller.criterion.forgetting=20.0", "controller.supervisor.hysteresis=0.05"],
         "panda": ["controller.gamma=8.0", "controller.criterion.regularization=0.01",
                   "controller.criterion.forgetting=20.0", "controller.supervisor.hysteresis=0.05"]}
UR5["issue target, friction in the model, rho = 20 /s"] = UR5["issue target, friction in the model"] + RHO20
UR5["the same, both at the tuned grid's gains"] = UR5["issue target, friction in the model"] + TUNED["ur5"]
PANDA["issue target, friction in the model, rho = 20 /s"] = PANDA["issue target, friction in the model"] + RHO20
PANDA["the same, both at the tuned grid's gains"] = PANDA["issue target, friction in the model"] + TUNED["panda"]
# sensor noise on top of the rho = 20 rows (the *_payload_realarm.toml configs by least squares): white noise of sigma on the measured q
# and 10 sigma on q-dot (seed 0), sigma from below one encoder count (2^18 per revolution: 2.4e-5 rad) to the
# compare grids' noise condition (1e-4 rad)
for sigma in (1e-5, 3e-5, 1e-4):
    noise = [f"simulation.noise.q={sigma}", f"simulation.noise.dq={10 * sigma}", "simulation.noise.seed=0"]
    UR5[f"rho = 20 /s, sensor noise {sigma:g} rad"] = UR5["issue target, friction in the model, rho = 20 /s"] + noise
    PANDA[f"rho = 20 /s, sensor noise {sigma:g} rad"] = PANDA["issue target, friction in the model, rho = 20 /s"] + noise


def row(config, label, sets):
    sc = Scenario.from_toml(config, settings=sets)
    out = []
    for name, s in (("hybrid", sc), ("adaptive SMC", sc.baseline())):
        tr = s.run(raise_on_divergence=False)
        m = s.metrics(tr)
        w = m["windows"]
        est = [float(tr.theta_hat[min(int(round(t / tr.period)) - 1, len(tr.t) - 1), 0]) for t in (12.0, 20.0)]
        re = reidentification(sc, tr) if name == "hybrid" else None
        out.append((name, tr.status, w["after_pickup"]["rms_error"], w["after_drop"]["rms_error"], est, re))
    (_, st, h1, h2, he, re), (_, st2, a1, a2, ae, _) = out
    reid = " / ".join("never" if r["seconds"] is None else f"{r['seconds']:.2f} s" for r in re)
    print(f"| {label} | {h1:.3g} / {h2:.3g} | {a1:.3g} / {a2:.3g} | {a1 / h1:.2g}x / {a2 / h2:.2g}x | "
          f"{he[0]:.3g} / {he[1]:.3g} | {ae[0]:.3g} / {ae[1]:.3g} | {reid} |"
          + ("" if st == st2 == "ok" else f" ({st}, {st2})"), flush=True)


def main(which):
    config, table = {"ur5": ("configs/ur5_payload.toml", UR5), "panda": ("configs/panda_payload.toml", PANDA)}[which]
    print(f"\n{config}, 20 s, RMS error (rad) after the pick-up / after the drop, the estimate (kg) at 12 s / "
          f"20 s (true 3 / 1 kg), re-identification within one candidate\n")
    print("| condition | hybrid RMS | adaptive SMC RMS | ratio | hybrid estimate | adaptive SMC estimate | "
          "hybrid re-identifies |")
    print("|---|---|---|---|---|---|---|")
    for label, sets in table.items():
        row(config, label, sets)


if __name__ == "__main__":
    for w in sys.argv[1:] or ["ur5", "panda"]:
        main(w)
