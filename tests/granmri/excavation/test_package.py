"""granmri.excavation as a package: its public names, one module per step."""

import importlib

import granmri.excavation as exc


def test_public_names_listed_and_importable():
    assert len(set(exc.__all__)) == len(exc.__all__)
    for name in exc.__all__:
        assert not name.startswith("_")
        assert getattr(exc, name) is not None
    # the function, not its module, is granmri.excavation.analyze
    assert callable(exc.analyze) and exc.analyze.__module__ == "granmri.excavation.analysis"
    for mod in ("rig", "layers", "photos", "rectify", "colours", "profiles", "stitch", "analysis", "calibration"):
        m = importlib.import_module(f"granmri.excavation.{mod}")
        for name in m.__all__:
            assert getattr(exc, name) is getattr(m, name), (mod, name)
