"""model: the reference physics.

Scenes (:mod:`model.scene`), the deterministic narrow-band model
(:mod:`model.analytic`), and the fluctuating narrow band: random mesh
(:mod:`model.mesh`), weakest-band kernel (:mod:`model.band`), Monte Carlo ensembles
(:mod:`model.ensemble`) and the a/d calibration (:mod:`model.calibrate`).
"""

from model.scene import Layer, Material, Scene, SceneError, list_scenes, load_scene, scene_path

__all__ = ["Scene", "Material", "Layer", "SceneError", "load_scene", "scene_path", "list_scenes"]
