"""Robot models: the dynamics, as Python objects and as compiled records.

* :class:`Robot`: the contract (a regressor linear in theta; the rest derived);
* :class:`TwoLinkPlanar`: the paper's arm, eq. (4), with hand-optimised kernels;
* ``SerialChain`` (``hsmc.models.serial_chain``): any serial URDF arm parsed by
  Pinocchio into arrays, with compiled recursive algorithms (needs ``hsmc[robotics]``);
* ``PinocchioRobot``, ``MujocoTwoLink``: Python robots through Pinocchio and MuJoCo,
  for cross-checks (general path).
"""

from .robot import CompiledForm, Robot, TwoLinkPlanar, advance

__all__ = ["CompiledForm", "Robot", "TwoLinkPlanar", "advance"]
