"""Compile the engine's entry points before the test suite, in three processes.

``make test`` runs this first: on a cold numba cache (a fresh clone, or any edit to a
compiled source) each loop specialisation costs 60-90 s of CPU to compile.  Run here side
by side instead of one after another inside the first tests that need them (and in both
test workers at once), the test workers then load them from the disk cache (``_jit.py``).
The groups split the compiled entry points between them, none compiled twice:

- ``two_link``: the baselines' sample (which every other entry point calls, so it is
  compiled first and the others wait for it: ``_signal``/``_wait_for``), the two-link loop;
- ``chain``: the chain kernels' Python entry points (needing none of it), the chain loop;
- ``python_entry``: what calls ``decide`` compiled once (``control/_step.py`` contract 5): a
  Python robot, the general path, the deployed step, one after another, since each calls
  the one before it.  This one process more than there are cores runs while the two loops
  compile (about 200 s each), instead of after them on one core with the other idle.

Nothing is asserted: the tests check the numbers.

    python tests/warm_cache.py            # all groups, one process each
    python tests/warm_cache.py two_link   # one group in this process
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CONFIGS = Path(__file__).resolve().parents[1] / "src" / "hsmc" / "configs"
#: the folder where a group writes a file once a step is in the cache (_signal, _wait_for)
SYNC = "HSMC_WARM_CACHE_SYNC"


def two_link() -> None:
    """The paper's arm: the loop's two-link specialisation, metrics, the control sample's start
    for a compiled robot, the two-link kernels' Python entry points."""
    import numpy as np

    _baselines_first()
    _stamp("two_link: baselines' sample")
    sc = _short("fig3_alg2.toml")
    sc.metrics(sc.run())
    _stamp("two_link: the two-link loop and metrics")
    comp = sc.components()
    comp.controller.init(comp.q0, comp.dq0, 1e-3)  # start_py
    _stamp("two_link: start_py")
    robot = _python_arm()
    robot.mass_matrix(comp.q0, comp.theta)
    robot.coriolis_matrix(comp.q0, comp.dq0, comp.theta)
    robot.forward_dynamics(comp.q0, comp.dq0, np.zeros(2), comp.theta)
    robot.advance(comp.q0.copy(), comp.dq0.copy(), np.zeros(2), comp.theta, 1e-3)


def _python_arm():
    """The paper's arm without its compiled form: the general path's Python robot."""
    import hsmc

    class PythonArm(hsmc.TwoLinkPlanar):
        def compiled(self):
            return None

    return PythonArm()


def _python_robot() -> None:
    """A Python robot's path through the control sample (init_state, sliding, decide_py),
    which calls the compiled decide (``decide_called``) that the general path compiled."""
    import hsmc

    robot = _python_arm()
    ctrl = hsmc.HybridSMC(hsmc.AdaptiveSMC(robot, gamma=10.0),
                          hsmc.CandidateFamily.diagonal(-10, 10, 0.5, p=2, n=2, k=15.0, phi=0.7),
                          hsmc.Instantaneous(dwell=0.03), hsmc.MeasuredCriterion((-10, -10), (10, 10)))
    hsmc.simulate(robot, [8.0, 8.0], [2.0, 2.0], [0.0, 0.0], hsmc.PrefilteredSquareWave(), ctrl,
                  hsmc.Timing(duration=0.01, dt=1e-3, control_period=1e-3))


def _baselines_first() -> None:
    """The baselines' compiled sample (control._baselines: about 45 s of CPU), which every loop
    and control-sample entry point calls: compiled here first, then the chain group, which
    waited for it, loads it from the cache instead of compiling it a second time."""
    import numpy as np

    import hsmc
    from hsmc.control import _baselines as BL
    from hsmc.control import _step as S
    from hsmc.control.pd_gravity import PDGravity
    P = PDGravity(hsmc.TwoLinkPlanar()).params(1e-3)
    X, W = S.new_state(2, 2, P), S.new_work(2, 2)
    BL.start(P, X, W)
    BL.sample(P, X, W, 0, np.zeros(2))
    _signal("baselines")


def _stamp(what: str) -> None:
    print(f"warm_cache: {what} done at {time.perf_counter() - T0:.0f} s", flush=True)


T0 = time.perf_counter()


def _signal(step: str) -> None:
    """Tell the other groups that ``step`` is in the cache."""
    if SYNC in os.environ:
        (Path(os.environ[SYNC]) / step).write_text("ready")


def _wait_for(step: str, timeout: float = 300.0) -> None:
    """Wait (asleep, leaving the core to the others) until another group has cached ``step``;
    after ``timeout`` go on and compile what is missing here."""
    folder = os.environ.get(SYNC)
    t0 = time.perf_counter()
    while folder and not (Path(folder) / step).exists() and time.perf_counter() - t0 < timeout:
        time.sleep(0.5)


def chain() -> None:
    """A serial chain (the UR5): the chain kernels' Python entry points, the generic loop."""
    from hsmc.models.serial_chain import SerialChain
    from hsmc.testing import check_robot
    # first, while the two-link group compiles the baselines' sample (_baselines_first): the
    # chain kernels' Python entry points, which need none of it (about 44 s)
    check_robot(SerialChain.example("ur5"), n_states=1)
    _signal("check_robot")
    _stamp("chain: check_robot")
    _wait_for("baselines")
    _stamp("chain: waited for the baselines' sample")
    sc = _short("ur5_payload.toml")
    sc.metrics(sc.run())
    _stamp("chain: the chain loop")


def _short(config: str):
    """A bundled config run for 0.05 s without its events or windows: enough to compile its path."""
    import hsmc
    return hsmc.Scenario.from_toml(CONFIGS / config).with_overrides(
        {"simulation.duration": 0.05, "events": [], "metrics.windows": {}})


def python_entry() -> None:
    """The entry points from Python that call the compiled ``decide`` (``decide_called``): a
    Python robot's path (``decide_py``), the general path on the UR5 (the control sample
    for a compiled robot, ``control_sample_py``), the deployed step, which calls it."""
    from hsmc.deploy import RealtimeController
    _wait_for("baselines")
    _stamp("python_entry: waited for the baselines' sample")
    _python_robot()
    _stamp("python_entry: a Python robot")
    _wait_for("check_robot")  # the general path's plant calls the chain kernels' Python entry points
    sc = _short("ur5_payload.toml")
    sc.run(path="general")
    _stamp("python_entry: the general path")
    rt = RealtimeController(sc)
    comp = sc.components()
    rt.reset(comp.q0, comp.dq0)
    for k in range(3):
        rt.step(k * rt.period, comp.q0, comp.dq0)


GROUPS = {"two_link": two_link, "chain": chain, "python_entry": python_entry}


def main(argv) -> int:
    if argv:
        for name in argv:
            t = time.perf_counter()
            GROUPS[name]()
            print(f"warm_cache: group {name} in {time.perf_counter() - t:.0f} s", flush=True)
        return 0
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, **{SYNC: tmp})
        procs = [subprocess.Popen([sys.executable, __file__, name], env=env) for name in GROUPS]
        codes = [p.wait() for p in procs]
    print(f"warm_cache: {', '.join(GROUPS)} in {time.perf_counter() - t0:.0f} s (exit codes {codes})", flush=True)
    return 0  # a failure here shows again, with its message, in the tests


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
