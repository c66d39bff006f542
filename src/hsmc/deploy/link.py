"""The loop between a robot's interface and the guarded controller: one implementation,
for the UR and Franka adapters and the rehearsal alike.

A :class:`Link` is a robot's interface as the loop sees it::

    connect()                        # open the interface; raises LinkError (one line)
    read() -> (t, q, dq, tau_J)      # blocks until the next cycle; t: the robot's clock (s),
                                     # tau_J the measured joint torque or None
    write(command)                   # the command for this cycle (its convention: Link.gravity_compensated)
    hold()                           # on the way out: zero command (the robot's own gravity compensation)
    close()

Contract of :func:`run`:

1. It warms the compiled step (a few throw-away steps), connects, sets the controller's
   output convention from the link (a robot that
   compensates gravity gets tau - g(q; theta_robot)), resets the controller at the first
   state and steps it at every cycle with t measured from that state; the command goes out
   in the same cycle.  The step's time (the controller's, from the call to the return) is
   recorded per sample.
2. It stops when the run's reference ends (the guard trips ``reference_end``), when
   ``stop`` is set (the guard trips ``stopped``: Ctrl-C), or at ``duration``; after a trip
   it keeps stepping (the safe action) for ``settle`` seconds, then holds and closes the
   link, whatever happened (``finally``).  A link's error (the robot refused a command)
   ends the run the same way, and is returned, not raised.
3. A link that bounds the command's rate (``max_torque_rate``, the Franka's 1000 N m/s)
   needs a guard whose rate limit is within it: ValueError otherwise, before connecting.
4. The cyclic garbage collector is frozen and off during the loop (a collection can take
   milliseconds); it is restored after.
"""

from __future__ import annotations

import gc
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from .safety import Reason, SafetyLayer

__all__ = ["Link", "LinkError", "RunResult", "run", "MissingLibrary", "require"]


class LinkError(RuntimeError):
    """The robot's interface failed or refused (one line: what, and what to do)."""


class MissingLibrary(ImportError):
    """An adapter's library is not installed: the message names the extra."""


def require(module: str, extra: str, modules=None):
    """``module`` (from ``modules``, a dict of stand-ins, when given), or MissingLibrary naming
    the extra that installs it."""
    if modules is not None:
        if module not in modules:
            raise MissingLibrary(f"{module} is not among the given modules")
        return modules[module]
    import importlib
    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingLibrary(f"{module} is not installed: pip install 'hsmc[{extra}]'") from None


class Link(ABC):
    """A robot's interface (module docstring): subclasses implement connect, read, write and
    hold (abstract: a subclass without one cannot be built); close does nothing unless
    overridden."""

    #: control rate (Hz)
    rate: float = 1000.0
    #: the robot adds its own gravity compensation to the command
    gravity_compensated: bool = True
    #: the largest command rate the robot accepts (N m/s; inf: no bound)
    max_torque_rate: float = np.inf
    #: the load the robot compensates (None: the model's nominal theta)
    theta_robot = None
    name = "robot"

    @abstractmethod
    def connect(self) -> None:
        ...

    @abstractmethod
    def read(self):
        ...

    @abstractmethod
    def write(self, command: np.ndarray) -> None:
        ...

    @abstractmethod
    def hold(self) -> None:
        ...

    def close(self) -> None:
        pass


@dataclass
class RunResult:
    """What :func:`run` did: samples stepped, the step times (ns, per sample), why it ended,
    and the link's error if it had one."""

    samples: int
    step_ns: np.ndarray
    ended: str
    error: str | None = None
    trips: list = field(default_factory=list)
    counters: dict = field(default_factory=dict)

    def step_percentiles(self) -> dict:
        """p50, p99, p99.9 and max of the step time, in microseconds."""
        s = self.step_ns[:self.samples] / 1e3
        if s.size == 0:
            return {"p50": None, "p99": None, "p99.9": None, "max": None}
        return {"p50": float(np.percentile(s, 50)), "p99": float(np.percentile(s, 99)),
                "p99.9": float(np.percentile(s, 99.9)), "max": float(s.max())}


def _check_rate(layer: SafetyLayer, link: Link) -> None:
    if np.isfinite(link.max_torque_rate):
        rate = layer.controller._lim.rate_max
        if np.any(rate > link.max_torque_rate):
            raise ValueError(f"deploy.torque_rate: {link.name} accepts commands changing by at most "
                             f"{link.max_torque_rate:g} N m/s; set deploy.torque_rate <= {link.max_torque_rate:g} "
                             f"(got {np.max(rate):g})")


def run(link: Link, layer: SafetyLayer, duration: float | None = None, stop=None, settle: float = 0.5,
        on_sample=None) -> RunResult:
    """The loop of the module docstring; ``stop`` an object with ``is_set()`` (a
    threading.Event), ``on_sample(k)`` called after each write (progress, viewers)."""
    _check_rate(layer, link)
    rt = layer.controller
    capacity = rt.samples + int(settle * link.rate) + 16
    step_ns = np.zeros(capacity, np.int64)
    rt.set_output(link.gravity_compensated, link.theta_robot)
    ended, error, k = "duration", None, 0
    frozen = gc.isenabled()
    rt.warm()  # the compiled step's first calls, before the robot's cycles
    gc.collect()  # before the robot's cycles start: a full collection can take 100 ms
    gc.freeze()
    gc.disable()
    try:
        link.connect()
    except BaseException:
        gc.unfreeze()
        if frozen:
            gc.enable()
        raise
    try:
        t, q, dq, tau_j = link.read()
        t0 = t
        layer.reset(q, dq)
        settle_until = None
        perf = time.perf_counter_ns
        while True:
            a = perf()
            layer.step(t - t0, q, dq, tau_measured=tau_j)
            b = perf()
            if k < capacity:
                step_ns[k] = b - a
            link.write(rt.command)
            k += 1
            if on_sample is not None:
                on_sample(k)
            if stop is not None and stop.is_set() and not rt.tripped:
                layer.trip(Reason.STOPPED)
            if rt.tripped and settle_until is None:
                settle_until = t + settle
                ended = Reason(rt.tripped).name.lower()
            if settle_until is not None and t >= settle_until:
                break
            if duration is not None and t - t0 >= duration and settle_until is None:
                layer.trip(Reason.STOPPED)
            t, q, dq, tau_j = link.read()
    except Exception as exc:  # noqa: BLE001 - the robot's error ends the run: reported, not raised
        error = f"{type(exc).__name__}: {exc}".splitlines()[0]
        ended = "link_error"
    finally:
        try:
            link.hold()
        except Exception as exc:  # noqa: BLE001 - e.g. the robot already stopped: said, not raised
            error = error or f"on hold: {type(exc).__name__}: {exc}".splitlines()[0]
        finally:
            link.close()
            gc.unfreeze()
            if frozen:
                gc.enable()
    return RunResult(min(k, capacity), step_ns, ended, error, list(rt.log.trips), rt.counters())
