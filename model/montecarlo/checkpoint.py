"""Checkpoints of a Monte Carlo ensemble: its running sums, written atomically.

A checkpoint is an ``.npz`` file holding the integer sums of D and of the band
crossings, the summaries of the realizations done, their number, the ensemble's
description (``meta``: scene, seed, mesh policy, grid, scale, shape; JSON) and a
SHA-256 digest of all of them.  :func:`load_checkpoint` refuses a file that is
corrupted or was made for another ensemble, and leaves it untouched.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from granmri.report import atomic_write

__all__ = ["CHECKPOINT_VERSION", "CheckpointError", "checkpoint_meta", "checkpoint_digest",
           "save_checkpoint", "load_checkpoint"]

CHECKPOINT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint file that is corrupted or belongs to another ensemble."""


def checkpoint_meta(scene, seed, mesh_policy, grid, scale, shape):
    """The description of an ensemble that a checkpoint must match, as it reads back
    from the file.

    Parameters
    ----------
    scene : model.Scene
    seed : int
    mesh_policy : str
    grid : float or list of float
        The output grid's cell size, mm (``[dy, dz]`` where they differ).
    scale : float
        Mesh scale.
    shape : (int, int)
        Shape (nz, ny) of the sums.

    Returns
    -------
    dict
    """
    meta = {"version": CHECKPOINT_VERSION, "scene": scene.to_dict(), "seed": int(seed),
            "mesh_policy": str(mesh_policy), "grid": grid, "scale": float(scale),
            "shape": list(shape)}
    return json.loads(json.dumps(meta, sort_keys=True))   # as it reads back from the file


def checkpoint_digest(meta_json, arrays):
    """SHA-256 (hex) of a checkpoint's ``meta`` JSON and its arrays (a dict, by name)."""
    h = hashlib.sha256(meta_json.encode())
    for name in sorted(arrays):
        h.update(name.encode())
        h.update(np.ascontiguousarray(arrays[name]).tobytes())
    return h.hexdigest()


def save_checkpoint(path, meta, D, B, stats, npath, n_done):
    """Write the running sums ``D`` and ``B`` (band crossings), the first ``n_done``
    columns of ``stats`` and entries of ``npath``, ``meta`` (:func:`checkpoint_meta`)
    and their digest to ``path``, atomically."""
    arrays = {"D_sum": D, "B_sum": B, "stats": stats[:, :n_done], "npath": npath[:n_done],
              "n_done": np.array([n_done], dtype=np.int64)}
    meta_json = json.dumps(meta, sort_keys=True)
    digest = checkpoint_digest(meta_json, arrays)

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, meta=np.array(meta_json), digest=np.array(digest), **arrays)

    atomic_write(path, write)


def load_checkpoint(path, meta):
    """The arrays of the checkpoint at ``path`` (``D_sum``, ``B_sum``, ``stats``,
    ``npath``, ``n_done``), checked against its digest and against ``meta``.

    Raises
    ------
    CheckpointError
        If the file is not a checkpoint, is corrupted, or was made for another scene,
        seed, mesh policy, grid, scale or shape (naming the file and the key).
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        meta_json = str(data.pop("meta"))
        digest = str(data.pop("digest"))
        theirs = json.loads(meta_json)
    except Exception as exc:
        raise CheckpointError(f"{path}: not an ensemble checkpoint, or corrupted ({type(exc).__name__}: "
                              f"{exc}); left untouched") from None
    if checkpoint_digest(meta_json, data) != digest:
        raise CheckpointError(f"{path}: checkpoint is corrupted (checksum mismatch); left untouched")
    for key in ("version", "scene", "seed", "mesh_policy", "grid", "scale", "shape"):
        if theirs.get(key) != meta[key]:
            what = theirs.get(key)
            if key == "scene":
                what = (what or {}).get("name", "?") + " (or a variant of it)"
                mine = meta["scene"]["name"]
            else:
                mine = meta[key]
            raise CheckpointError(f"{path}: checkpoint was made for {key} = {what}, not {mine}; "
                                  "left untouched (give another --checkpoint file)")
    return data
