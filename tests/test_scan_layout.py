"""The per-scanner layout: old flat module paths resolve to the moved modules."""

import importlib

import pytest

import biofoot.scan


@pytest.mark.parametrize("old", sorted(biofoot.scan.MOVED))
def test_old_paths_are_the_moved_modules(old):
    new = importlib.import_module(biofoot.scan.MOVED[old])
    assert importlib.import_module(old) is new
    assert getattr(biofoot.scan, old.rsplit(".", 1)[1]) is new
    assert new.__spec__.name == new.__name__ == biofoot.scan.MOVED[old]


def test_virtual_package_keeps_the_fringe_scanner_names():
    from biofoot.scan import virtual
    from biofoot.scan.virtual import fringe

    assert virtual.render is fringe.render and virtual.Mesh is fringe.Mesh
    from biofoot.scan import fpp
    from biofoot.scan.fpp import pipeline

    assert fpp.run is pipeline.run
