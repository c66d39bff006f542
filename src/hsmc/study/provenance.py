"""What a run needs to be reproduced: the resolved config, the versions, the files' hashes.

1. :func:`input_files` lists the files a scenario reads besides its config: the robot's
   URDF (a file given by path, or the example-robot-data file of a bundled robot) and a
   sampled reference's CSV, each ``{"role", "path", "sha256"}`` (absolute paths).  The
   hashes are cached per (path, size, inode, mtime), so a sweep reads each file once.
2. :func:`resolved_config` is the scenario's config with every default filled in, its
   file paths absolute and no null entries: a TOML-ready dict that ``hsmc run`` reproduces
   the run from (``hsmc run OUT/config.toml``).
3. :func:`provenance` adds the versions of hsmc and of what computed the run (Python,
   numpy, numba, pinocchio, mujoco, pydantic), the command line, the source config and the
   :func:`input_files`.  :func:`write_run_record` writes ``config.toml`` and
   ``provenance.json`` into a run folder, atomically; ``hsmc report`` shows both.
4. :func:`content_digest` is what a run id hashes besides the config (``study.batch.run_id``):
   the hashes of the input files, so an edited URDF or reference file gives new ids.
"""

from __future__ import annotations

import hashlib
import os
import sys
import threading
from importlib import metadata
from pathlib import Path

__all__ = ["input_files", "resolved_config", "provenance", "write_run_record", "content_digest"]

_HASHES: dict = {}
_LOCK = threading.Lock()


def file_sha256(path) -> str:
    """The sha256 of a file's bytes (hex), cached on its path, size, inode and mtime."""
    path = Path(path)
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_ino, st.st_mtime_ns)
    with _LOCK:
        digest = _HASHES.get(key)
    if digest is None:
        h = hashlib.sha256()
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        digest = h.hexdigest()
        with _LOCK:
            if len(_HASHES) > 4096:
                _HASHES.clear()
            _HASHES[key] = digest
    return digest


def _robot_urdf(config, base_dir) -> str | None:
    robot = config.plant.robot
    if isinstance(robot, str):
        if robot == "two_link_planar":
            return None
        name = robot
    elif getattr(robot, "urdf", None) is not None:
        p = Path(robot.urdf)
        return str((p if p.is_absolute() else Path(base_dir) / p).resolve())
    else:
        name = robot.example
    try:
        from ..models.mujoco_plant import example_urdf_path
        return example_urdf_path(name)
    except (ImportError, ValueError):
        return None


def _reference_file(config, base_dir) -> str | None:
    ref = config.reference
    if ref.kind != "sampled":
        return None
    p = Path(ref.file)
    return str((p if p.is_absolute() else Path(base_dir) / p).resolve())


def input_files(scenario) -> list:
    """Contract 1."""
    out = []
    for role, path in (("robot", _robot_urdf(scenario.config, scenario.base_dir)),
                       ("reference", _reference_file(scenario.config, scenario.base_dir))):
        if path is not None and os.path.isfile(path):
            out.append({"role": role, "path": path, "sha256": file_sha256(path)})
    return out


def content_digest(scenario) -> bytes:
    """Contract 4: the input files' hashes, in order (empty when the config names none)."""
    return "".join(f"{f['role']}={f['sha256']};" for f in input_files(scenario)).encode()


def _drop_none(x):
    if isinstance(x, dict):
        return {k: _drop_none(v) for k, v in x.items() if v is not None}
    if isinstance(x, list):
        return [_drop_none(v) for v in x]
    return x


def resolved_config(scenario) -> dict:
    """Contract 2."""
    data = scenario.to_dict()
    robot = data["plant"]["robot"]
    if isinstance(robot, dict) and robot.get("urdf") is not None:
        robot["urdf"] = _robot_urdf(scenario.config, scenario.base_dir)
    if data["reference"].get("kind") == "sampled":
        data["reference"]["file"] = _reference_file(scenario.config, scenario.base_dir)
    return _drop_none(data)


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def provenance(scenario, source=None, argv=None, sets=()) -> dict:
    """Contract 3."""
    from .. import __version__
    versions = {"hsmc": __version__, "python": sys.version.split()[0]}
    for dist in ("numpy", "numba", "scipy", "pydantic", "pin", "mujoco", "example-robot-data"):
        v = _version(dist)
        if v is not None:
            versions[dist] = v
    src = None
    if source is not None and Path(source).is_file():
        src = {"path": str(Path(source).resolve()), "sha256": file_sha256(source)}
    return {"format": "hsmc-run/1", "versions": versions, "command": list(sys.argv if argv is None else argv),
            "source_config": src, "set": list(sets), "files": input_files(scenario),
            "reproduce": "hsmc run config.toml --out DIR (this folder's config.toml has every default and "
                         "absolute file paths; the files' sha256 say whether they changed)"}


def write_run_record(folder, scenario, source=None, sets=()) -> list:
    """Contract 3: ``config.toml`` and ``provenance.json`` in ``folder`` (atomic writes);
    returns their paths."""
    import json

    import tomli_w

    from .._io import atomic_open
    folder = Path(folder)
    cfg, prov = folder / "config.toml", folder / "provenance.json"
    text = ("# the resolved config of this run (every default filled in, file paths absolute): "
            "hsmc run config.toml --out DIR reproduces it\n" + tomli_w.dumps(resolved_config(scenario)))
    with atomic_open(cfg, "w") as fh:
        fh.write(text)
    with atomic_open(prov, "w") as fh:
        json.dump(provenance(scenario, source, sets=sets), fh, indent=1)
        fh.write("\n")
    return [cfg, prov]
