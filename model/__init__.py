"""model: the reference physics.

Scenes (:mod:`model.scene`); the variational narrow-band model: the paper's closed
forms (:mod:`model.analytic`) and the numerical solver of the functional for any
scene (:mod:`model.narrow_band`); the fluctuating narrow band (Monte Carlo,
:mod:`model.montecarlo`: random mesh, weakest-band kernel, ensembles, checkpoints and
the a/d calibration); measurements of fields and bands (:mod:`model.measure`: centre
lines, crossings, angles from the interface normal with errors, Snell ratio); the
choice of the cheapest model for a question (:mod:`model.solve`); fits of measured
fields (:mod:`model.fit`: one experiment with errors beside its model, the friction
ratio; :mod:`model.series_fit`: a series of experiments; :mod:`model.series_report` and
:mod:`model.html`: its self-contained report); and the model side's figures and files
(:mod:`model.report`).  The package itself exports the scene names (importing
it loads neither numba nor xarray).
"""

from model.scene import Layer, Material, Scene, SceneError, list_scenes, load_scene, scene_path

__all__ = ["Scene", "Material", "Layer", "SceneError", "load_scene", "scene_path", "list_scenes"]
