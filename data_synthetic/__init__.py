"""data_synthetic: forward renderers from a model field to raw data of known truth.

:mod:`data_synthetic.mri` renders MRI scan series of tracers (with the truth table),
:mod:`data_synthetic.study` writes such a series as a ParaVision study (localizer included),
:mod:`data_synthetic.excavation` renders excavation layer photos (with the true
boundaries, markers and camera poses); ``reference/`` holds the small committed datasets.
"""

__all__ = ["mri", "excavation", "study"]
