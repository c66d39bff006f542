"""Units of the quantities hsmc reports: parameters by name, config keys, metrics.

1. :func:`parameter_unit` is the unit a parameter's name implies (``payload_mass`` -> kg,
   ``forearm_link_mcx`` -> kg·m, ``..._Izz`` -> kg·m²); :func:`parameter_units` gives a
   robot's, the paper's arm included (θ = (m1 l², m2 l²): kg·m²).
2. :func:`key_unit` is the unit of a dotted config key as sweeps vary it
   (``plant.theta.0``, ``plant.q0.2``, ``controller.supervisor.dwell``, ``events.1.theta.0``),
   given the robot's parameter units; "" when the key has none.
3. :data:`METRIC_UNITS` are the units of the metrics of ``study.metrics``.
"""

from __future__ import annotations

import re

__all__ = ["parameter_unit", "parameter_units", "config_parameter_units", "key_unit", "METRIC_UNITS",
           "with_unit", "metric_unit"]

_UNIT_SUFFIX = {"m": "kg", "mass": "kg", "mcx": "kg·m", "mcy": "kg·m", "mcz": "kg·m",
                "ixx": "kg·m²", "ixy": "kg·m²", "ixz": "kg·m²", "iyy": "kg·m²", "iyz": "kg·m²", "izz": "kg·m²",
                "fv": "N·m·s/rad", "fc": "N·m"}  # fv, fc: a joint's friction in the model (models.friction_model)


def parameter_unit(name: str | None) -> str:
    """The unit a parameter's name implies ("" if none): mass / ..._m -> kg, ..._mcx -> kg·m
    (first moments), ..._Ixx .. _Izz -> kg·m² (inertias), e.g. payload_mass -> "kg",
    upper_arm_link_Izz -> "kg·m²"."""
    if not name:
        return ""
    low = str(name).lower()
    last = re.split(r"[_\s.]+", low)[-1]
    if last in _UNIT_SUFFIX:
        return _UNIT_SUFFIX[last]
    if "mass" in low:
        return "kg"
    return ""


def parameter_units(robot) -> list:
    """Contract 1: one unit per parameter of ``robot`` ("" where its name implies none)."""
    base = getattr(robot, "base", None)
    if getattr(robot, "friction_layout", None) is not None and base is not None:  # friction in the model
        return parameter_units(base) + [parameter_unit(n) for n in robot.param_names[int(base.p):]]
    if getattr(robot, "name", "").startswith("two_link_planar"):
        return ["kg·m²"] * int(robot.p)  # theta_i = m_i l^2 (eq. 4)
    names = getattr(robot, "param_names", None) or [None] * int(robot.p)
    return [parameter_unit(n) for n in names]


def config_parameter_units(plant: dict) -> list:
    """The parameter units of a config's ``[plant]`` table (as data, no robot built): the
    paper's arm kg·m²; a payload's mass kg, its first moments kg·m, its inertias kg·m²;
    uncertain links their 10 parameters each."""
    robot = plant.get("robot", "two_link_planar")
    if robot == "two_link_planar":
        return ["kg·m²", "kg·m²"]
    ten = ["kg"] + ["kg·m"] * 3 + ["kg·m²"] * 6
    if plant.get("links"):
        return ten * len(plant["links"])
    kind = (plant.get("payload") or {}).get("parameters", "mass")
    return {"mass": ["kg"], "mass_com": ["kg"] + ["kg·m"] * 3, "inertia": ten}.get(kind, [])


#: units of config keys (the joint index, if any, stripped); "theta" keys take the robot's
_KEY_UNITS = {
    "plant.q0": "rad", "plant.dq0": "rad/s", "plant.load.com": "m", "plant.load.gyration": "m",
    "controller.friction.epsilon": "rad/s", "controller.friction.viscous_max": "N·m·s/rad",
    "controller.friction.coulomb_max": "N·m", "controller.friction.viscous0": "N·m·s/rad",
    "controller.friction.coulomb0": "N·m", "simulation.duration": "s", "simulation.dt": "s",
    "simulation.control_period": "s", "simulation.noise.q": "rad", "simulation.noise.dq": "rad/s",
    "controller.lam": "1/s", "controller.phi": "rad/s", "controller.tau_max": "N·m",
    "controller.supervisor.dwell": "s", "controller.supervisor.sigma": "1/s", "controller.supervisor.dead_zone": "rad/s",
    "controller.supervisor.detect_forgetting": "1/s", "controller.criterion.filter_bandwidth": "rad/s",
    "controller.criterion.forgetting": "1/s", "reference.amplitude": "rad", "reference.period": "s",
    "reference.wn": "rad/s", "reference.omega": "rad/s", "reference.offset": "rad", "reference.initial": "rad",
    "events.time": "s", "metrics.transient": "s",
    # the baselines' own keys (docs/method.md section 10)
    "controller.dwell": "s", "controller.forgetting": "1/s", "controller.filter_bandwidth": "rad/s",
    "controller.window": "s", "controller.record_period": "s",
}


def key_unit(key: str, param_units=None, gains: str = "given") -> str:
    """Contract 2."""
    parts = [p for p in str(key).split(".") if not p.isdigit() and p != "*"]
    if parts and parts[0] in ("x", "m"):
        parts = parts[1:]
    base = ".".join(parts)
    idx = [int(p) for p in str(key).split(".") if p.isdigit()]
    if base in ("plant.theta", "events.theta", "controller.theta_hat0", "controller.lower", "controller.upper",
                "controller.delta", "controller.candidates.lower", "controller.candidates.upper",
                "controller.candidates.step"):
        units = list(param_units or [])
        if not units:
            return ""
        k = idx[-1] if idx else 0
        if len(set(units)) == 1:
            return units[0]
        return units[k] if k < len(units) else ""
    if base in ("controller.k1", "controller.k2") and gains == "given":
        return "N·m·(s/rad)^½" if base.endswith("k1") else "N·m/s"
    if base in ("controller.kd", "controller.k"):
        if gains == "scaled":
            return "1/s" if base.endswith("kd") else "rad/s²"
        return "N·m·s/rad" if base.endswith("kd") else "N·m"
    return _KEY_UNITS.get(base, "")


#: units of the metrics (``study.metrics``)
METRIC_UNITS = {"rms_error": "rad", "peak_error": "rad", "iae": "rad·s", "control_effort": "N²·m²",
                "chattering": "N·m/s", "peak_torque": "N·m", "switches": "", "resets": ""}


def with_unit(label: str, unit: str) -> str:
    """``label [unit]`` (the label alone without a unit)."""
    return f"{label} [{unit}]" if unit else label


def metric_unit(key: str) -> str:
    """The unit of a metric key (``rms_error``, ``windows.late.rms_error``, ``m.peak_torque``)."""
    return METRIC_UNITS.get(str(key).split(".")[-1], "")
