"""Robot models: the dynamics, as Python objects and as compiled records.

* :class:`Robot`: the contract (a regressor linear in theta; the rest derived);
* :class:`TwoLinkPlanar`: the paper's arm, eq. (4), with hand-optimised kernels;
* ``SerialChain`` (``hsmc.models.serial_chain``): any serial URDF arm parsed by
  Pinocchio into arrays, with compiled recursive algorithms (needs ``hsmc[robotics]``);
* :class:`JointFrictionModel`: a robot with per-joint friction in its parameters;
* ``PinocchioRobot``, ``MujocoTwoLink``: Python robots through Pinocchio and MuJoCo,
  for cross-checks (general path).
"""


from .._lazy import attach

_NAMES = {
    "CompiledForm": ".robot",
    "Robot": ".robot",
    "TwoLinkPlanar": ".robot",
    "advance": ".robot",
    "rk4": ".robot",
    "JointFrictionModel": ".friction_model",
}


__all__ = sorted(n for n in _NAMES if not n.startswith("_"))
__getattr__, __dir__ = attach(globals(), _NAMES)
