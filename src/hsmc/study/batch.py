"""Batches: many scenarios that differ in values, in parallel over the machine's cores.

``run_batch(scenarios)`` runs each scenario (fast path where it applies) on a pool of
threads, one per core by default: the compiled loop releases the GIL (``nogil``), so the
threads really run in parallel, with no process start-up and no pickling.  The
reference is sampled once per distinct (reference, timing) pair and shared.

Results come back in input order, metrics for every run and trajectories on request;
a run that diverges is reported (``status``) rather than raised, so one bad point of a
sweep does not lose the others.  A checkpoint file makes a sweep resumable, and a Dask
client spreads it over a cluster.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
from pathlib import Path
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field

from ..sim import compiled as fastpath
from ..sim.simulator import simulate

__all__ = ["run_batch", "BatchResult", "scenario_key"]


@dataclass
class BatchResult:
    """``metrics[i]`` is the metrics dict of ``scenarios[i]``; ``trajectories[i]`` too when kept."""

    metrics: list
    trajectories: list | None = None
    paths: list = field(default_factory=list)
    resumed: int = 0  # runs taken from the checkpoint instead of simulated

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
                        comp.events, comp.state_bound, raise_on_divergence=False, noise=comp.noise)
    return scenario.metrics(traj), (traj if keep else None), traj.path


def scenario_key(scenario) -> str:
    """A stable fingerprint of a scenario: its full config and the bytes of a sampled
    reference file (checkpoint entries must match it)."""
    h = hashlib.sha256(json.dumps(scenario.to_dict(), sort_keys=True, allow_nan=True).encode())
    ref = scenario.config.reference
    if ref.kind == "sampled":
        path = Path(ref.file) if Path(ref.file).is_absolute() else scenario.base_dir / ref.file
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _load_checkpoint(path) -> dict:
    """{index: (key, metrics, path)} from a JSON-lines checkpoint; a torn last line (a
    crash while writing) is ignored."""
    done = {}
    if path is None or not os.path.exists(path):
        return done
    with open(path) as fh:
        for line in fh:
            try:
                rec = json.loads(line)
                done[int(rec["index"])] = (rec["key"], rec["metrics"], rec["path"])
            except (ValueError, KeyError, TypeError):
                continue
    return done


def _run_remote(scenario, keep):
    """What a Dask worker runs: one scenario with its own reference cache."""
    return _run_one(scenario, _ReferenceCache(), keep)


def run_batch(scenarios, *, workers: int | None = None, keep_trajectories: bool = False,
              progress=None, checkpoint=None, client=None) -> BatchResult:
    """Run ``scenarios`` (an iterable of :class:`hsmc.Scenario`) and return their metrics.

    * ``workers`` threads on this machine (default: all cores), or ``client``: a
      ``dask.distributed.Client``, to spread the runs over a cluster instead;
    * ``checkpoint``: a JSON-lines file that receives each run's metrics as soon as it
      ends; a later call with the same file skips the runs already recorded there (an
      entry counts only if its scenario's config is unchanged), so a long sweep that is
      interrupted loses nothing it finished.  Trajectories are not checkpointed;
    * ``progress(done, total)`` is called after each run.
    """
    scenarios = list(scenarios)
    if checkpoint is not None and keep_trajectories:
        raise ValueError("keep_trajectories cannot be combined with checkpoint (trajectories are not checkpointed)")
    if checkpoint is not None and any(sc.replaced_components for sc in scenarios):
        raise ValueError("checkpoint needs scenarios described by their config alone: "
                         "components replaced with with_components() cannot be fingerprinted")
    n = len(scenarios)
    metrics, trajs, paths = [None] * n, [None] * n, [None] * n
    keys = [scenario_key(sc) for sc in scenarios] if checkpoint is not None else [None] * n
    resumed = 0
    for i, (key, m, path) in _load_checkpoint(checkpoint).items():
        if i < n and key == keys[i]:
            metrics[i], paths[i] = m, path
            resumed += 1
    todo = [i for i in range(n) if metrics[i] is None]
    lock = threading.Lock()
    done = resumed

    def finish(i, result):
        nonlocal done
        metrics[i], trajs[i], paths[i] = result
        with lock:
            if checkpoint is not None:
                with open(checkpoint, "a") as fh:
                    fh.write(json.dumps({"index": i, "key": keys[i], "path": paths[i], "metrics": metrics[i]}) + "\n")
            done += 1
        if progress is not None:
            progress(done, n)

    if client is not None:
        from distributed import as_completed as dask_completed
        futures = client.map(_run_remote, [scenarios[i] for i in todo], keep=keep_trajectories, pure=False)
        index = {f.key: i for f, i in zip(futures, todo)}
        for fut in dask_completed(futures):
            finish(index[fut.key], fut.result())
    else:
        cache = _ReferenceCache()
        with ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
            futures = {pool.submit(_run_one, scenarios[i], cache, keep_trajectories): i for i in todo}
            for fut in as_completed(futures):
                finish(futures[fut], fut.result())
    return BatchResult(metrics, trajs if keep_trajectories else None, paths, resumed)
