"""granmri: the experiment side of the toolkit.

Displacement fields (:mod:`granmri.fields`), scan readers and writers
(:mod:`granmri.io`), tracer location and linking (:mod:`granmri.tracers`), the MRI
and excavation pipelines, erf profile fits (:mod:`granmri.profiles`) and the
comparison of experiment with model.  This package contains no physics model and
never imports :mod:`model`.
"""

__version__ = "0.1.0"

__all__ = ["__version__", "fields", "io", "tracers", "mri", "excavation", "profiles", "compare", "report", "cli"]
