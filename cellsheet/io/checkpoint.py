"""Checkpoints inside the output file, and resuming from them.

A checkpoint is the group ``/checkpoint``: one dataset per tissue column plus the clock, the
next free id and the random generator's state (JSON). It is rewritten every
``output.checkpoint_every`` steps and when a run is interrupted (Ctrl-C, SIGTERM). Resuming
drops any frame stored after the checkpoint, restores the state and continues; because every
step rebuilds its geometry from positions alone, the continued run is bit-identical to one
that was never interrupted.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import h5py
import numpy as np

from ..errors import OutputError
from ..hooks import Rule, hookimpl


def write_checkpoint(h5: h5py.File, sim) -> None:
    """Replace ``/checkpoint`` in an open (SWMR-writing) file with the state of ``sim``.

    In SWMR mode groups cannot be deleted, so the datasets are created once (resizable) and
    overwritten in place."""
    state = sim.state_dict()
    grp = h5.require_group("checkpoint") if "checkpoint" in h5 else None
    if grp is None:
        raise OutputError("the output file has no checkpoint group")
    tissue = state["tissue"]
    for name, col in tissue.items():
        if name not in grp:
            raise OutputError(f"checkpoint has no column '{name}' (created before a rule added "
                              "it?)")
        ds = grp[name]
        ds.resize(len(col), axis=0)
        ds[...] = col
    grp["meta"][0] = json.dumps({"step": state["step"], "next_id": state["next_id"],
                                 "rng": state["rng"], "n": len(tissue["id"])})
    h5.flush()


def create_checkpoint_group(h5: h5py.File, sim) -> None:
    """Datasets for every tissue column (must exist before SWMR mode starts)."""
    grp = h5.create_group("checkpoint")
    for name in sim.tissue.columns:
        col = sim.tissue[name]
        grp.create_dataset(name, shape=(0, *col.shape[1:]), maxshape=(None, *col.shape[1:]),
                           dtype=col.dtype, chunks=(4096, *col.shape[1:]))
    grp.create_dataset("meta", shape=(1,), dtype=h5py.string_dtype())
    grp["meta"][0] = ""


def read_checkpoint(h5: h5py.File) -> dict | None:
    if "checkpoint" not in h5:
        return None
    meta = h5["checkpoint/meta"][0]
    meta = meta.decode() if isinstance(meta, bytes) else meta
    if not meta:
        return None
    meta = json.loads(meta)
    n = int(meta["n"])
    tissue = {name: h5["checkpoint"][name][:n] for name in h5["checkpoint"] if name != "meta"}
    return {"step": meta["step"], "next_id": meta["next_id"], "rng": meta["rng"],
            "tissue": tissue}


class Checkpointer(Rule):
    """Observer that rewrites the checkpoint every ``every`` steps (into the writer's file)."""

    name = "checkpoint"

    def __init__(self, writer, every: int):
        super().__init__()
        self.writer = writer
        self.every = int(every) if every else None
        writer.checkpointer = self

    def write(self, sim) -> None:
        if self.writer.file is not None:
            write_checkpoint(self.writer.file, sim)

    @hookimpl(trylast=True)  # after the frame of the same step is written
    def cellsheet_observe(self, sim):
        if self.every and sim.step_index % self.every == 0:
            self.write(sim)


def resume(path, *, steps: int | None = None, registry: dict | None = None):
    """A Simulation (and its writer) continuing the run stored in ``path``."""
    from ..scene import scene_from_dict
    from ..scheduler import Simulation
    from .hdf5 import FrameWriter

    path = Path(path)
    if not path.exists():
        raise OutputError(f"cannot resume: {path} does not exist")
    try:
        with h5py.File(path, "r", libver="latest", swmr=True) as h5:
            state = read_checkpoint(h5)
            scene_text = h5.attrs["scene"]
            seed = int(h5.attrs["seed"])
            base_dir = h5.attrs.get("base_dir", ".")
    except (OSError, KeyError) as exc:
        raise OutputError(f"cannot resume from {path}: not a cellsheet output file ({exc})") \
            from None
    if state is None:
        raise OutputError(f"cannot resume from {path}: it holds no checkpoint")
    scene = scene_from_dict(tomllib.loads(scene_text), registry=registry, source=str(path),
                            base_dir=str(base_dir))
    if steps is not None:
        import attrs

        scene = attrs.evolve(scene, run=attrs.evolve(scene.run, steps=int(steps)))
    from ..scene import scene_to_toml

    writer = FrameWriter(path, scene.output.every, append_after=int(state["step"]),
                         vertices=scene.output.vertices,
                         scene_text=scene_to_toml(scene) if steps is not None else None)
    Checkpointer(writer, scene.output.checkpoint_every)
    sim = Simulation(scene, seed=seed, registry=registry,
                     observers=[writer, writer.checkpointer])
    sim.load_state(state)
    return sim, writer


def state_equal(a: dict, b: dict) -> bool:
    """Two state dicts hold the same numbers (for tests)."""
    if a["step"] != b["step"] or a["next_id"] != b["next_id"]:
        return False
    return all(np.array_equal(a["tissue"][k], b["tissue"][k], equal_nan=True)
               for k in a["tissue"])
