"""Batches: many scenarios that differ in values, in parallel over the machine's cores.

``run_batch(scenarios)`` runs each scenario (fast path where it applies) on a pool of
threads, one per core by default: the compiled loop releases the GIL (``nogil``), so the
threads really run in parallel, with no process start-up and no pickling.  The
reference is sampled once per distinct (reference, timing) pair and shared.

Results come back in input order, metrics for every run and trajectories on request;
a run that diverges is reported (``status``) rather than raised, so one bad point of a
sweep does not lose the others.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field

from . import fastpath
from .simulator import simulate

__all__ = ["run_batch", "BatchResult"]


@dataclass
class BatchResult:
    """``metrics[i]`` is the metrics dict of ``scenarios[i]``; ``trajectories[i]`` too when kept."""

    metrics: list
    trajectories: list | None = None
    paths: list = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.metrics)

    def column(self, key: str) -> list:
        """One metric across the batch, e.g. ``result.column("rms_error")``."""
        return [m[key] for m in self.metrics]


class _ReferenceCache:
    """Samples each distinct (reference, timing) once; thread-safe."""

    def __init__(self):
        self._lock = threading.Lock()
        self._data = {}

    def get(self, reference, timing):
        try:
            key = (reference, timing)
            hash(key)
        except TypeError:  # unhashable user reference: no sharing
            return reference.sample(timing.grid())
        with self._lock:
            if key not in self._data:
                self._data[key] = reference.sample(timing.grid())
            return self._data[key]


def _run_one(scenario, cache, keep):
    comp = scenario.components()
    if fastpath.unsupported_reason(comp) is None and scenario.config.simulation.path != "general":
        traj = fastpath.simulate_fast(comp, raise_on_divergence=False, metrics_only=not keep,
                                      reference_samples=cache.get(comp.reference, comp.timing))
    else:
        traj = simulate(comp.robot, comp.theta, comp.q0, comp.dq0, comp.reference, comp.controller, comp.timing,
                        comp.events, comp.state_bound, raise_on_divergence=False)
    return scenario.metrics(traj), (traj if keep else None), traj.path


def run_batch(scenarios, *, workers: int | None = None, keep_trajectories: bool = False,
              progress=None) -> BatchResult:
    """Run ``scenarios`` (an iterable of :class:`hsmc.Scenario`) on ``workers`` threads
    (default: all cores).  ``progress(done, total)`` is called after each run."""
    scenarios = list(scenarios)
    workers = workers or os.cpu_count() or 1
    cache = _ReferenceCache()
    metrics, trajs, paths = [None] * len(scenarios), [None] * len(scenarios), [None] * len(scenarios)
    done = 0
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(_run_one, sc, cache, keep_trajectories): i for i, sc in enumerate(scenarios)}
        for fut in as_completed(futures):
            i = futures[fut]
            metrics[i], trajs[i], paths[i] = fut.result()
            done += 1
            if progress is not None:
                progress(done, len(scenarios))
    return BatchResult(metrics, trajs if keep_trajectories else None, paths)
