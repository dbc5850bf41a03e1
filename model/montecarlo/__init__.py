"""model.montecarlo: the fluctuating narrow band (Monte Carlo, paper section 3).

The random mesh (:mod:`~model.montecarlo.mesh`), the weakest band of one realization
(:mod:`~model.montecarlo.band`, its numba kernels in the private ``_band_kernels``
beside it), ensembles of realizations (:mod:`~model.montecarlo.ensemble`, on threads
or a dask cluster), their checkpoints (:mod:`~model.montecarlo.checkpoint`) and the
a/d calibration (:mod:`~model.montecarlo.calibrate`).
"""

from model.montecarlo.band import (
    Band,
    BandUnreachableError,
    BucketParameters,
    bucket_parameters,
    realization_key,
    realization_keys,
    realization_R,
    weakest_band,
)
from model.montecarlo.calibrate import Calibration, ZoneWidth, calibrate_a_over_d, mean_zone_width
from model.montecarlo.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from model.montecarlo.ensemble import (
    MESH_SEED_TAG,
    EnsembleResult,
    OutputGrid,
    mesh_for,
    mesh_index,
    mesh_seed,
    moving_corners,
    output_grid,
    MeshPolicy,
    parse_mesh_policy,
    run,
    simulate,
)
from model.montecarlo.mesh import Mesh, MeshEstimate, available_memory, build_mesh, check_memory, estimate_mesh

__all__ = [
    "Mesh", "MeshEstimate", "build_mesh", "estimate_mesh", "check_memory", "available_memory",
    "Band", "weakest_band", "realization_key", "realization_keys", "realization_R",
    "BucketParameters", "bucket_parameters", "BandUnreachableError",
    "run", "simulate", "EnsembleResult", "OutputGrid", "output_grid", "MeshPolicy", "parse_mesh_policy",
    "mesh_index", "mesh_seed", "mesh_for", "moving_corners", "MESH_SEED_TAG",
    "CheckpointError", "save_checkpoint", "load_checkpoint",
    "Calibration", "ZoneWidth", "calibrate_a_over_d", "mean_zone_width",
]
