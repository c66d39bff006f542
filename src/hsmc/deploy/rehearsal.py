"""The rehearsal: the controller as on the robot, against a MuJoCo arm in another process,
paced to wall-clock time (``hsmc rehearse CONFIG.toml``).

Contract:

1. The plant is MuJoCo's (``models.mujoco_plant``: ``MujocoArm`` from the robot's URDF,
   ``MujocoTwoLink`` for the paper's arm) with the scenario's theta, events and
   measurement noise, in a process of its own (``multiprocessing``, spawn).  It emulates
   the robot's interface: from the controller's first read (t_start) it publishes the state
   of cycle k at t_k = t_start + k T exactly (sleep, then a spin), until told to stop; waits for the command of cycle k until t_{k+1} minus the
   time one integration takes (1.5 x its median at start-up + 50 us, within [100 us, T / 2]),
   then integrates the period with the
   command held; a command not there by then is a deadline miss and the latest one
   received is held (as a UR holds it, as a Franka's missed packet does).  When the
   simulation itself publishes more than a period late (a stall of the plant process), its
   clock waits for it (counted as a stall, not as the controller's miss).  A robot that
   compensates gravity (``robot`` "ur" or "franka") gets the command plus g(q) of its own
   model at ``theta_robot`` (a second MuJoCo model of the arm).
2. State and command go through shared memory (``multiprocessing.shared_memory``), each
   block behind a sequence counter (a seqlock: odd while written; a reader retries until
   it reads the same even value before and after copying), which x86's ordered stores
   make safe between the two processes.
3. The controller side runs as it would on the robot: the adapter of ``robot``
   (``URLink`` over ``fakes.fake_ur_rtde``, ``FrankaLink`` over ``fakes.fake_pylibfranka``,
   or a plain link for "none"), whose fake library talks to the plant's shared memory
   (:class:`RehearsalArm`), the guard (``SafetyLayer`` with the config's ``[deploy]``
   limits) and the loop of ``link.run``.  No library is needed.
4. The report: deadline misses (count, share of cycles), the latency from a state's
   publication to its command's arrival and the controller's step time (percentiles and
   histograms, microseconds), the trips, the tracking (the scenario's metrics on the
   rehearsal's samples until the reference's end) against ``Scenario.run()`` of the same
   scenario (the same period and duration), and the load average before and after.
5. ``rt_priority`` > 0 runs both processes with SCHED_FIFO at that priority, each on its
   own core (the controller on 0, the plant on 1), as robot control loops run; refused
   (not root, no such policy): one line, and it runs without.  Ctrl-C or SIGTERM
   (``stop`` set) trips ``stopped``: the safe action runs for the
   settle time, the plant stops, and everything is written atomically; the plant process
   ignores SIGINT, so it keeps the arm simulated during the safe action.  ``viewer``
   shows the arm in MuJoCo's passive viewer in the plant process, when there is a display
   (else one line, and it runs without).
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing as mp
import os
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._io import atomic_open
from . import fakes
from .link import Link, LinkError, run
from ..study.batch import strict_json
from .realtime import RealtimeController
from .safety import SafetyLayer, SafetyLimits

__all__ = ["rehearse", "RehearsalArm", "Rehearsal", "prepare", "ROBOTS"]

#: robot -> (its control rate, Hz; does it compensate gravity)
ROBOTS = {"ur": (500.0, True), "franka": (1000.0, True), "none": (None, False)}
_H_INTS = 8  # header: [0] state seq, [1] command seq, [2] stop, [3] status, [4] misses, [5] cycles, [6] go
ST_STARTING, ST_READY, ST_RUNNING, ST_DONE, ST_ERROR = 0, 1, 2, 3, 4
_STATE_SEQ, _CMD_SEQ = 0, 1  # the header's sequence counters
LATENCY_BINS_US = (0, 50, 100, 200, 300, 500, 700, 1000, 1500, 2000, 5000, np.inf)


def _layout(n: int) -> dict:
    """Float64 offsets of the shared blocks (after the int64 header)."""
    state = _H_INTS  # t, the time it was published (perf_counter: one clock for both processes), q, dq, tau
    cmd = state + 2 + 3 * n  # the state's index it answers, the time it was sent, command
    return {"state": state, "cmd": cmd, "size": (cmd + 2 + n) * 8}


class _Shared:
    """The shared memory of contract 2, opened by name in either process."""

    def __init__(self, n: int, name: str | None = None):
        from multiprocessing import shared_memory
        self.n, self.lay = n, _layout(n)
        self.shm = shared_memory.SharedMemory(name=name, create=name is None, size=self.lay["size"])
        self.ints = np.ndarray((_H_INTS,), np.int64, self.shm.buf, 0)
        self.f = np.ndarray((self.lay["size"] // 8,), np.float64, self.shm.buf, 0)
        s, c = self.lay["state"], self.lay["cmd"]
        self.state = self.f[s:s + 2 + 3 * n]
        self.cmd = self.f[c:c + 2 + n]
        if name is None:
            self.ints[:] = 0

    @property
    def name(self):
        return self.shm.name

    def write(self, seq_i: int, block, values) -> None:
        self.ints[seq_i] += 1  # odd: being written
        block[:] = values
        self.ints[seq_i] += 1

    def read(self, seq_i: int, block, out) -> int:
        """``out`` = the block, consistent; returns the (even) sequence it was read at."""
        while True:
            s1 = int(self.ints[seq_i])
            if s1 & 1:
                continue
            out[:] = block
            if int(self.ints[seq_i]) == s1:
                return s1

    def close(self, unlink=False):
        del self.ints, self.f, self.state, self.cmd
        self.shm.close()
        if unlink:
            self.shm.unlink()


# ----------------------------------------------------------------------------- the plant process

@dataclass
class PlantSpec:
    """What the plant process needs (picklable)."""

    config: dict
    base_dir: str
    shm_name: str
    n: int
    period: float
    cycles: int
    gravity: bool
    theta_robot: list | None
    viewer: bool
    rt_priority: int = 0


def _build_plant(spec: PlantSpec):
    from ..models import mujoco_plant
    from ..sim.simulator import event_schedule
    from ..study.scenario import Scenario
    sc = Scenario.from_dict(spec.config, Path(spec.base_dir))
    comp = sc.components()
    robot = comp.robot
    if robot.name == "two_link_planar":
        arm, model = mujoco_plant.MujocoTwoLink(), None
    else:
        arm = mujoco_plant.MujocoArm(robot, urdf_path=getattr(robot, "urdf_path", None))
        model = mujoco_plant.MujocoArm(robot, urdf_path=getattr(robot, "urdf_path", None), check=False) \
            if spec.gravity else None
    steps, thetas = event_schedule(comp.theta, comp.events, comp.timing)
    noise = None
    if comp.noise is not None:
        noise = comp.noise.draw(spec.cycles + 1, robot.n)
    theta_robot = np.asarray(spec.theta_robot if spec.theta_robot is not None else robot.nominal_theta(), float) \
        if spec.gravity else None
    return comp, arm, model, (steps, thetas), noise, theta_robot


def _viewer(arm, wanted: bool):
    if not wanted:
        return None
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print("viewer: no display (DISPLAY is not set); rehearsing without it", flush=True)
        return None
    try:
        import mujoco.viewer
        return mujoco.viewer.launch_passive(arm.model, arm.data)
    except Exception as exc:  # noqa: BLE001 - a viewer that cannot open is no reason to stop
        print(f"viewer: cannot open ({type(exc).__name__}: {exc}); rehearsing without it".splitlines()[0],
              flush=True)
        return None


def realtime_priority(priority: int, cpu: int | None = None) -> str | None:
    """SCHED_FIFO at ``priority`` (0: leave the scheduling alone) and, with ``cpu``, this
    process on that core, as robot control loops run (ur_rtde's rt_priority, libfranka's
    RealtimeConfig); None when done, else why not (one line)."""
    if priority <= 0:
        return None
    try:
        if cpu is not None and (os.cpu_count() or 1) > cpu:
            os.sched_setaffinity(0, {cpu})
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (AttributeError, PermissionError, OSError) as exc:
        return f"real-time priority {priority} refused ({type(exc).__name__}: {exc}); running without it"
    return None


def _plant_main(spec: PlantSpec, conn) -> None:
    """The plant process (contract 1): its log goes back through ``conn`` at the end."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the controller's to handle
    why = realtime_priority(spec.rt_priority, cpu=1)
    if why:
        print(f"plant: {why}", flush=True)
    sh = _Shared(spec.n, spec.shm_name)
    try:
        comp, arm, model, events, noise, theta_robot = _build_plant(spec)
        log = _plant_loop(spec, sh, comp, arm, model, events, noise, theta_robot)
        sh.ints[3] = ST_DONE
        conn.send(log)
    except Exception as exc:  # noqa: BLE001 - reported to the controller side in one line
        sh.ints[3] = ST_ERROR
        conn.send({"error": f"{type(exc).__name__}: {exc}".splitlines()[0]})
    finally:
        sh.close()


def _integration_budget(arm, model, theta_robot, comp, theta, m, h, period) -> float:
    """Seconds to reserve for one period's integration: 1.5 x the median of 20 tries + 50 us,
    at least 100 us, at most half the period (an integration that overruns it publishes late:
    ``publish_late`` in the report)."""
    q, dq = comp.q0.copy(), comp.dq0.copy()
    times = []
    for _ in range(20):
        a = time.perf_counter()
        for _ in range(m):
            u = np.zeros(len(q)) + (model.gravity(q, theta_robot) if model is not None else 0.0)
            arm.advance(q, dq, u, theta, h)
        times.append(time.perf_counter() - a)
    return min(max(1.5 * float(np.median(times[5:])) + 50e-6, 100e-6), 0.5 * period)


def _wait_until(t_target: float) -> None:
    """Sleep until 300 us before ``t_target``, then spin."""
    while True:
        left = t_target - time.perf_counter()
        if left <= 0:
            return
        if left > 600e-6:
            time.sleep(left - 300e-6)


def _plant_loop(spec, sh, comp, arm, model, events, noise, theta_robot) -> dict:
    n, T, K = spec.n, spec.period, spec.cycles
    m = comp.timing.substeps
    h = T / m
    ev_steps, ev_thetas = events
    theta = np.array(comp.theta, float)
    q, dq = comp.q0.copy(), comp.dq0.copy()
    budget = _integration_budget(arm, model, theta_robot, comp, theta, m, h, T)
    viewer = _viewer(arm, spec.viewer)
    rec = {name: np.full((K + 1, n), np.nan) for name in ("q", "dq", "tau")}
    rec["theta"] = np.full((K + 1, theta.size), np.nan)
    latency = np.full(K + 1, np.nan)  # s from a state's publication to its command's arrival
    late = np.full(K + 1, np.nan)  # s the publication came after its time
    missed = np.zeros(K + 1, bool)
    cmd = np.zeros(n)
    got = np.zeros(2 + n)
    next_ev, k = 0, 0
    sh.ints[3] = ST_READY
    while not sh.ints[6]:  # the controller side says go
        if sh.ints[2]:
            return {"cycles": 0}
        time.sleep(0.001)
    sh.ints[3] = ST_RUNNING
    import gc
    gc.collect()  # no collection in the loop (a full one takes tens of ms in this process)
    gc.freeze()
    gc.disable()
    stalls = 0
    t_start = time.perf_counter()
    u = np.zeros(n)
    for k in range(K + 1):  # K: a cap; the controller side says stop
        while next_ev < len(ev_steps) and ev_steps[next_ev] <= k * m:
            theta = ev_thetas[next_ev].copy()
            next_ev += 1
        qm, dqm = (q, dq) if noise is None else (q + noise[0][k], dq + noise[1][k])
        tau_now = u + (model.gravity(q, theta_robot) if model is not None else 0.0)
        block = np.concatenate(([k * T, 0.0], qm, dqm, tau_now))
        _wait_until(t_start + k * T)
        published = time.perf_counter()
        late[k] = published - (t_start + k * T)
        if late[k] > T:  # the simulation itself stalled: its clock waits for it (not the controller's miss)
            t_start += late[k]
            stalls += 1
        block[1] = published
        sh.write(_STATE_SEQ, sh.state, block)
        rec["q"][k], rec["dq"][k], rec["tau"][k], rec["theta"][k] = q, dq, tau_now, theta
        if k == K or sh.ints[2]:
            break
        deadline = t_start + (k + 1) * T - budget
        while True:  # the command for this state, until the deadline
            s = sh.read(_CMD_SEQ, sh.cmd, got)
            if (s and int(got[0]) >= k) or time.perf_counter() >= deadline:
                break
            time.sleep(50e-6)
        if s and int(got[0]) == k:
            latency[k] = got[1] - published  # sent - published, one clock
        elif s:  # a miss counts once the controller commands (before, the robot just runs)
            missed[k] = True
            sh.ints[4] += 1
        if s:
            cmd[:] = got[2:]
        for j in range(m):
            while next_ev < len(ev_steps) and ev_steps[next_ev] <= k * m + j:
                theta = ev_thetas[next_ev].copy()
                next_ev += 1
            u = cmd + (model.gravity(q, theta_robot) if model is not None else 0.0)
            q, dq = arm.advance(q, dq, u, theta, h)
        u = cmd
        sh.ints[5] = k + 1
        if viewer is not None and k % max(1, int(round(1 / (30 * T)))) == 0:
            viewer.sync()
    if viewer is not None:
        viewer.close()
    cycles = k + 1
    return {"cycles": cycles, "budget": budget, "latency": latency[:cycles], "missed": missed[:cycles],
            "publish_late": late[:cycles], "stalls": stalls,
            **{name: a[:cycles] for name, a in rec.items()}}



# ----------------------------------------------------------------------------- the controller side

class RehearsalArm:
    """The arm behind the fake libraries (``fakes`` contract 4), over the plant's shared memory."""

    def __init__(self, shared: _Shared, period: float, process, gravity_model=None, theta_robot=None,
                 timeout: float = 1.0):
        self.sh, self.period, self.process = shared, period, process
        self.n = shared.n
        self._buf = np.zeros(2 + 3 * self.n)
        self._cmd = np.zeros(2 + self.n)
        self._model, self.theta_robot = gravity_model, theta_robot
        self.timeout = timeout
        self.cycles = -1  # the index of the state read last (-1: none yet)
        self.t = 0.0
        self.stopped = False
        self._seq = 0
        self.cmd = np.zeros(self.n)
        self.spin = min(0.3 * period, 400e-6)  # the wait spins this long before the state is due (a longer
        # spin under SCHED_FIFO ran into the kernel's real-time throttling: 20 ms stalls)
        self._q = self._dq = self._tau = np.zeros(self.n)

    def _start(self):
        """The plant's clock starts at the first read: its state 0 is the controller's first."""
        self.sh.ints[6] = 1
        give_up = time.perf_counter() + self.timeout
        while int(self.sh.ints[_STATE_SEQ]) < 2:
            if time.perf_counter() > give_up or self.sh.ints[3] in (ST_DONE, ST_ERROR):
                raise LinkError(f"the plant process published no first state (status {int(self.sh.ints[3])})")
        self._fetch()

    def _fetch(self):
        self._seq = self.sh.read(_STATE_SEQ, self.sh.state, self._buf)
        self.cycles = self._seq // 2 - 1
        n, b = self.n, self._buf
        self.t = float(b[0])
        self._q, self._dq, self._tau = b[2:2 + n].copy(), b[2 + n:2 + 2 * n].copy(), b[2 + 2 * n:].copy()

    def state(self):
        """The latest state the plant published (as a robot's interface reads it: no wait)."""
        if self.cycles < 0:
            self._start()
        elif int(self.sh.ints[_STATE_SEQ]) != self._seq:
            self._fetch()
        return self.t, self._q, self._dq, self._tau  # fresh arrays at each fetch: the caller may keep them

    def gravity(self, q):
        if self._model is None:
            return np.zeros(self.n)
        return np.asarray(self._model.gravity(q, self.theta_robot), dtype=float)

    def command(self, cmd) -> None:
        self.cmd = np.asarray(cmd, dtype=float)
        self._cmd[0] = self.cycles
        self._cmd[2:] = self.cmd
        self._cmd[1] = time.perf_counter()
        self.sh.write(_CMD_SEQ, self.sh.cmd, self._cmd)

    def advance(self) -> None:
        """Wait for the plant's next state (contract 1's clock), or LinkError when it stopped."""
        if self.cycles < 0:
            self._start()
            return
        expected = float(self._buf[1]) + self.period  # the last state's publication, and one period
        give_up = time.perf_counter() + self.timeout
        while int(self.sh.ints[_STATE_SEQ]) == self._seq:
            now = time.perf_counter()
            if now > give_up or self.sh.ints[3] in (ST_DONE, ST_ERROR):
                raise LinkError(f"the plant process published no state for {now - (give_up - self.timeout):.3g} s "
                                f"(status {int(self.sh.ints[3])})")
            if expected - now > self.spin + 300e-6:
                time.sleep(min(expected - now - self.spin, 0.005))
        self._fetch()

    def stop(self) -> None:
        self.stopped = True


class _PlainLink(Link):
    """A robot without a library (``robot = "none"``): the arm's state and command directly."""

    name = "rehearsal arm"

    def __init__(self, arm: RehearsalArm, rate: float, gravity: bool):
        self.arm, self.rate, self.gravity_compensated = arm, rate, gravity

    def connect(self):
        self._first = True

    def read(self):
        if not self._first:
            self.arm.advance()
        self._first = False
        t, q, dq, _ = self.arm.state()
        return t, q, dq, None

    def write(self, command):
        self.arm.command(command)

    def hold(self):
        self.arm.command(np.zeros(self.arm.n))


@dataclass
class Rehearsal:
    """A prepared rehearsal (:func:`prepare`): the scenario at the robot's rate, the robot."""

    scenario: object
    robot: str
    rate: float
    gravity: bool
    theta_robot: list | None = None


def prepare(scenario, robot: str | None = None, rate: float | None = None, duration: float | None = None,
            theta_robot=None) -> Rehearsal:
    """The scenario at ``rate`` (default: the robot's, "ur" 500 Hz, "franka" 1 kHz; "none":
    the config's) for ``duration`` (events after it dropped); ``robot`` None: "ur" for a UR5,
    "franka" for a Panda, else "none"."""
    from ..study.scenario import Scenario
    if not isinstance(scenario, Scenario):
        scenario = Scenario.from_toml(scenario)
    cfg = scenario.config
    if robot is None:
        robot = {"ur5": "ur", "panda": "franka"}.get(cfg.plant.robot if isinstance(cfg.plant.robot, str) else "",
                                                      "none")
    if robot not in ROBOTS:
        raise ValueError(f"--robot: unknown robot {robot!r}; expected one of {', '.join(ROBOTS)}")
    if getattr(cfg.controller, "friction", None) is not None:
        raise ValueError("controller.friction: not rehearsed yet (the MuJoCo arm takes theta without friction "
                         "entries; the arm's friction is the MJCF's)")
    if cfg.plant.load is not None:
        raise ValueError("plant.load: not rehearsed (the MuJoCo arm carries the model's point mass)")
    default_rate, gravity = ROBOTS[robot]
    rate = float(rate or default_rate or 1.0 / cfg.simulation.control_period)
    if not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"--rate: must be > 0 Hz (got {rate})")
    period = 1.0 / rate
    over = {}
    if abs(period - cfg.simulation.control_period) > 1e-15:
        ratio = period / cfg.simulation.dt
        over["simulation.control_period"] = period
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            over["simulation.dt"] = period
    dur = cfg.simulation.duration if duration is None else float(duration)
    if duration is not None:
        over["simulation.duration"] = dur
        over["events"] = [e.model_dump() for e in cfg.events if e.time <= dur]
    if over:
        scenario = scenario.with_overrides(over)
    return Rehearsal(scenario, robot, rate, gravity, None if theta_robot is None else list(theta_robot))


def _link(reh: Rehearsal, arm: RehearsalArm) -> Link:
    from .franka import FrankaLink
    from .ur import URLink
    if reh.robot == "ur":
        return URLink("rehearsal", frequency=reh.rate, theta_robot=reh.theta_robot,
                      modules=fakes.fake_ur_rtde(arm, max_frequency=max(500.0, reh.rate)))
    if reh.robot == "franka":
        return FrankaLink("rehearsal", theta_robot=reh.theta_robot, modules=fakes.fake_pylibfranka(arm))
    return _PlainLink(arm, reh.rate, reh.gravity)


def _limits(reh: Rehearsal, rt: RealtimeController) -> SafetyLimits:
    from ..study.config import DeployConfig
    from .franka import MAX_TORQUE_RATE
    deploy = reh.scenario.config.deploy or DeployConfig()
    limits = SafetyLimits.from_config(deploy, rt)
    if reh.robot == "franka" and deploy.torque_rate is None:  # the robot's bound, if the config gives none
        limits = dataclasses.replace(limits, torque_rate=0.95 * MAX_TORQUE_RATE,
                                     rate_trip_excess=max(limits.rate_trip_excess, 1e3))
    return limits


def rehearse(reh: Rehearsal, viewer: bool = False, stop=None, settle: float = 0.5, progress=None,
             rt_priority: int = 0, limits: dict | None = None) -> dict:
    """Run the rehearsal (contract of the module docstring); returns the report, with the
    controller (``"controller"``) and the plant's log (``"plant"``) for :func:`write`."""
    sc = reh.scenario
    rt = RealtimeController(sc)
    lim = _limits(reh, rt)
    layer = SafetyLayer(rt, dataclasses.replace(lim, **limits) if limits else lim)
    comp = sc.components()
    n, T = comp.robot.n, comp.timing.control_period
    cycles = comp.timing.n_samples + int(round((settle + 5.0) / T))  # a cap: the controller side stops it
    sh = _Shared(n)
    ctx = mp.get_context("spawn")
    recv, send = ctx.Pipe(duplex=False)
    spec = PlantSpec(sc.to_dict(), str(sc.base_dir), sh.name, n, T, cycles, reh.gravity, reh.theta_robot, viewer,
                     rt_priority)
    proc = ctx.Process(target=_plant_main, args=(spec, send), name="hsmc-plant", daemon=True)
    load_before = os.getloadavg()[0]
    proc.start()
    policy = os.sched_getscheduler(0) if rt_priority > 0 else None
    affinity = os.sched_getaffinity(0) if rt_priority > 0 else None
    why = realtime_priority(rt_priority, cpu=0)
    try:
        result, plant = _drive(reh, rt, layer, sh, proc, recv, stop, settle, progress)
    finally:
        if policy is not None and why is None:  # this process goes back to ordinary scheduling
            os.sched_setscheduler(0, policy, os.sched_param(0))
            os.sched_setaffinity(0, affinity)
        sh.ints[2] = 1
        proc.join(timeout=10)
        if proc.is_alive():
            proc.terminate()
        sh.close(unlink=True)
    report = _report(sc, rt, result, plant, T, load_before, os.getloadavg()[0])
    report["robot"], report["rate"], report["rt_priority"] = reh.robot, reh.rate, rt_priority
    report["notes"] = [w for w in (why,) if w]
    return {**report, "controller": rt, "plant_log": plant}


def _drive(reh, rt, layer, sh, proc, recv, stop, settle, progress):
    """Wait for the plant, say go, run the loop; (the loop's result, the plant's log)."""
    deadline = time.monotonic() + 120.0
    while sh.ints[3] < ST_READY:
        if not proc.is_alive() or time.monotonic() > deadline:
            raise LinkError("the plant process did not start" + (f": {recv.recv()['error']}" if recv.poll() else ""))
        time.sleep(0.01)
    if sh.ints[3] == ST_ERROR:
        raise LinkError(f"the plant process failed: {recv.recv().get('error')}")
    model = rt.model if reh.gravity else None
    th = reh.theta_robot if reh.theta_robot is not None else getattr(rt.model, "nominal_theta", lambda: None)()
    arm = RehearsalArm(sh, rt.period, proc, model, th)  # its first read starts the plant's clock
    link = _link(reh, arm)
    on_sample = (lambda k: progress(k)) if progress is not None else None
    result = run(link, layer, stop=stop, settle=settle, on_sample=on_sample)
    sh.ints[2] = 1
    plant = recv.recv() if recv.poll(15) else {"error": "the plant process sent no log"}
    return result, plant


def _histogram(values_us) -> dict:
    v = np.asarray(values_us, float)
    v = v[np.isfinite(v)]
    counts, _ = np.histogram(v, bins=np.asarray(LATENCY_BINS_US, float))
    pct = {} if v.size == 0 else {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)),
                                  "p99.9": float(np.percentile(v, 99.9)), "max": float(v.max())}
    labels = [f"{a:g}-{b:g}" if np.isfinite(b) else f">{a:g}" for a, b in zip(LATENCY_BINS_US, LATENCY_BINS_US[1:])]
    return {"percentiles_us": pct, "histogram_us": dict(zip(labels, counts.tolist()))}


def _report(sc, rt, result, plant, T, load_before, load_after) -> dict:
    """Contract 4."""
    rows = rt.samples
    traj = _trajectory(rt, plant, rows)
    offline = sc.run(raise_on_divergence=False)
    m_re, m_off = sc.metrics(traj), sc.metrics(offline)
    cycles = int(plant.get("cycles", 0))
    run_cycles = min(cycles, rows)
    missed = np.asarray(plant.get("missed", np.zeros(0, bool)))[:run_cycles]
    ratio = {"rms_error": _ratio(m_re["rms_error"], m_off["rms_error"])}
    for w in m_re.get("windows", {}):
        ratio[f"windows.{w}.rms_error"] = _ratio(m_re["windows"][w]["rms_error"], m_off["windows"][w]["rms_error"])
    return {
        "scenario": sc.name, "period": T, "samples": rows, "plant_cycles": cycles, "ended": result.ended,
        "error": result.error or plant.get("error"),
        "deadline_misses": int(missed.sum()), "deadline_miss_share": float(missed.mean()) if missed.size else None,
        "integration_budget_us": float(plant.get("budget", np.nan)) * 1e6,
        "latency": _histogram(np.asarray(plant.get("latency", []))[:run_cycles] * 1e6),
        "publish_late": _histogram(np.asarray(plant.get("publish_late", []))[:run_cycles] * 1e6),
        "plant_stalls": int(plant.get("stalls", 0)),
        "step": _histogram(result.step_ns[:result.samples] / 1e3), "trips": result.trips,
        "counters": result.counters, "tracking": {"rehearsal": m_re, "offline": m_off, "ratio": ratio},
        "load_average": {"before": load_before, "after": load_after},
        "trajectory": traj,
    }


def _ratio(a, b):
    return float(a / b) if a is not None and b and np.isfinite(a) and np.isfinite(b) else None


def _trajectory(rt, plant, rows):
    """The controller's log until the reference's end, with the plant's theta (true q, q̇ and
    theta from the plant where it logged them)."""
    traj = rt.log.trajectory()
    k = np.rint(traj.t / rt.period).astype(np.int64)
    keep = (k >= 0) & (k < rows) & (rt.log.arrays()["code"] == 0)
    theta = np.full((traj.t.size, rt.p), np.nan)
    if "theta" in plant:
        ok = keep & (k < plant["theta"].shape[0])
        theta[ok] = plant["theta"][k[ok]]
    sel = np.flatnonzero(keep)
    out = dataclasses.replace(traj, **{f: getattr(traj, f)[sel] for f in
                                       ("t", "q", "dq", "q_des", "dq_des", "ddq_des", "e", "s", "tau", "theta_hat",
                                        "candidate", "V")}, theta=theta[sel])
    if "q" in plant:  # the tracking error of the plant's true q (the controller measured q + noise)
        kk = k[sel]
        ok = kk < plant["q"].shape[0]
        out.e[ok] = plant["q"][kk[ok]] - out.q_des[ok]
    return out


def write(report: dict, out: Path, source: Path | None = None) -> list[Path]:
    """The rehearsal's folder: trajectory.csv (+ .json), metrics.json (the scenario's metrics
    of the rehearsal, with the offline run's and the ratios), rehearsal.json (the report),
    trajectory.png and the config; each file atomically."""
    out.mkdir(parents=True, exist_ok=True)
    traj = report["trajectory"]
    rt = report["controller"]
    files = [out / "trajectory.csv"]
    traj.write_csv(files[0])
    side = out / "trajectory.csv.json"
    _json(side, rt.log.summary())
    metrics = dict(report["tracking"]["rehearsal"])
    metrics.update(path="rehearsal", offline=report["tracking"]["offline"], ratio_to_offline=report["tracking"]["ratio"],
                   switch_log=traj.switch_table())
    _json(out / "metrics.json", metrics)
    _json(out / "rehearsal.json", {k: v for k, v in report.items() if k not in ("controller", "plant_log",
                                                                                  "trajectory")})
    files += [side, out / "metrics.json", out / "rehearsal.json"]
    from ..sim.plots import plot_run, save_figure
    try:
        save_figure(plot_run(traj, title=f"{traj.title} (rehearsal)"), out / "trajectory.png")
        files.append(out / "trajectory.png")
    except Exception:  # noqa: BLE001 - a figure is not the record
        pass
    if source is not None and Path(source).is_file():
        with atomic_open(out / Path(source).name, "wb") as fh:
            fh.write(Path(source).read_bytes())
        files.append(out / Path(source).name)
    return files


def _json(path, data):
    with atomic_open(path, "w") as fh:
        json.dump(strict_json(data), fh, indent=2)


def stop_on_signals():
    """SIGINT and SIGTERM set the returned event (the loop stops safely); returns (event,
    restore)."""
    ev = threading.Event()
    old = {}
    try:
        for s in (signal.SIGINT, signal.SIGTERM):
            old[s] = signal.signal(s, lambda signum, frame: ev.set())
    except ValueError:  # not the main thread
        pass
    return ev, lambda: [signal.signal(s, h) for s, h in old.items()]



def _say(msg: str, err: bool = False) -> None:
    import sys
    print(msg, file=sys.stderr if err else sys.stdout, flush=True)


def summary_lines(report: dict) -> list[str]:
    """The rehearsal in a few lines (the CLI's output)."""
    tr = report["tracking"]
    lat, step = report["latency"]["percentiles_us"], report["step"]["percentiles_us"]
    f = lambda d, k: f"{d[k]:.0f}" if d.get(k) is not None else "-"  # noqa: E731
    share = report["deadline_miss_share"]
    lines = [f"{report['scenario']}: {report['robot']} at {report['rate']:g} Hz, {report['samples']:,} samples, "
             f"ended {report['ended']}" + (f" ({report['error']})" if report["error"] else ""),
             f"  deadline misses: {report['deadline_misses']} of {report['plant_cycles']} cycles"
             + (f" ({100 * share:.3g} %)" if share is not None else ""),
             f"  state-to-command latency (us): p50 {f(lat, 'p50')}, p99 {f(lat, 'p99')}, max {f(lat, 'max')}; "
             f"step (us): p50 {f(step, 'p50')}, p99 {f(step, 'p99')}, max {f(step, 'max')}",
             f"  tracking RMS: rehearsal {tr['rehearsal']['rms_error']:.4g} rad, offline "
             f"{tr['offline']['rms_error']:.4g} rad (ratio {tr['ratio']['rms_error'] or float('nan'):.3g})"]
    for w, v in tr["rehearsal"].get("windows", {}).items():
        r = tr["ratio"].get(f"windows.{w}.rms_error")
        lines.append(f"  window {w}: RMS {v['rms_error']:.4g} rad (ratio to offline {r if r is None else f'{r:.3g}'})")
    for t in report["trips"]:
        lines.append(f"  trip at t = {t['t']:.4g} s: {t['message']} -> {t['action']}")
    lines.append(f"  load average {report['load_average']['before']:.2f} before, {report['load_average']['after']:.2f} "
                 "after" + (f"; SCHED_FIFO {report['rt_priority']}" if report.get("rt_priority") else ""))
    return lines + [f"  note: {n}" for n in report.get("notes", [])]


def cli_rehearse(config, out, robot=None, rate=None, duration=None, viewer=False, rt_priority=0) -> int:
    """``hsmc rehearse``: 0 done; 1 it ended on a link error or a trip before the reference's
    end (outputs written); 2 bad input (one line); 130 interrupted (the safe action ran,
    outputs written)."""
    from ..study.config import ConfigError
    out = Path(out)
    if out.exists() and not out.is_dir():
        _say(f"error: --out: {out} exists and is not a folder", True)
        return 2
    if duration is not None and not duration > 0:
        _say(f"error: --duration: must be > 0 s (got {duration})", True)
        return 2
    if rt_priority < 0 or rt_priority > 99:
        _say(f"error: --rt-priority: must be in [0, 99] (got {rt_priority})", True)
        return 2
    try:
        reh = prepare(config, robot, rate, duration)
        _limits(reh, RealtimeController(reh.scenario))  # refusals and bad limits before anything starts
    except (ConfigError, ValueError) as exc:
        _say(f"error: {exc}".splitlines()[0], True)
        return 2
    stop, restore = stop_on_signals()
    _say(f"rehearsing {reh.scenario.name} on a MuJoCo arm ({reh.robot}, {reh.rate:g} Hz, "
         f"{reh.scenario.config.simulation.duration:g} s); Ctrl-C stops it safely")
    try:
        report = rehearse(reh, viewer=viewer, stop=stop, rt_priority=rt_priority)
    except LinkError as exc:
        _say(f"error: {exc}", True)
        return 1
    finally:
        restore()
    files = write(report, out, Path(config))
    for line in summary_lines(report):
        _say(line)
    _say("outputs: " + ", ".join(str(f) for f in files))
    if stop.is_set():
        _say("interrupted: the safe action ran, the outputs are written", True)
        return 130
    return 1 if report["ended"] not in ("reference_end",) else 0
