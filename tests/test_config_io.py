"""Checked TOML tables and atomic outputs."""

from __future__ import annotations

import pytest

from biofoot.config import Table, load_toml
from biofoot.errors import ConfigError
from biofoot.io.atomic import atomic_dir, atomic_path, write_json


def test_table_values_and_unknown_keys():
    t = Table({"E": 7300, "nu": 0.3, "name": "bone", "v": [1, 2, 3], "typo": 1}, "m.toml [bone]")
    assert t.number("E", check=lambda v: v > 0, expect="> 0 MPa") == 7300.0
    assert t.number("nu") == 0.3
    assert t.string("name", choices=("bone", "soft")) == "bone"
    assert t.vector("v", 3) == (1.0, 2.0, 3.0)
    assert t.number("missing", 5.0) == 5.0
    with pytest.raises(ConfigError, match=r"m\.toml \[bone\]: unknown key\(s\) 'typo'"):
        t.done()


@pytest.mark.parametrize(
    ("data", "call", "match"),
    [
        (
            {"E": -5},
            lambda t: t.number("E", check=lambda v: v > 0, expect="> 0 MPa"),
            r"key 'E' must be > 0 MPa, got -5",
        ),
        ({"E": "x"}, lambda t: t.number("E"), r"key 'E' must be a number, got 'x'"),
        ({"E": True}, lambda t: t.number("E"), r"key 'E' must be a number"),
        ({"n": 1.5}, lambda t: t.number("n", integer=True), r"key 'n' must be an integer"),
        ({"E": float("nan")}, lambda t: t.number("E"), r"key 'E' must be finite"),
        ({}, lambda t: t.number("E"), r"missing required key 'E'"),
        ({"s": "b"}, lambda t: t.string("s", choices=("a",)), r"must be one of a; got 'b'"),
        ({"v": [1, 2]}, lambda t: t.vector("v", 3), r"list of 3 finite numbers"),
        ({"f": "nope.txt"}, lambda t: t.path("f", must_exist=True), r"nope\.txt does not exist"),
    ],
)
def test_table_bad_values_name_the_key(data, call, match, tmp_path):
    with pytest.raises(ConfigError, match=match):
        call(Table(data, "case.toml [x]", base=tmp_path))


def test_load_toml_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("a = [1, 2\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: invalid TOML"):
        load_toml(bad)
    with pytest.raises(ConfigError, match=r"none\.toml: file not found"):
        load_toml(tmp_path / "none.toml")


def test_atomic_dir_keeps_previous_result_on_failure(tmp_path):
    out = tmp_path / "stage"
    with atomic_dir(out) as d:
        (d / "a.txt").write_text("first")
    with pytest.raises(RuntimeError), atomic_dir(out) as d:
        (d / "a.txt").write_text("half-written")
        raise RuntimeError("boom")
    assert (out / "a.txt").read_text() == "first"
    assert [p.name for p in tmp_path.iterdir()] == ["stage"]  # no temp leftovers


def test_atomic_path_keeps_suffix_and_old_file(tmp_path):
    target = tmp_path / "x.json"
    write_json(target, {"a": 1})
    with pytest.raises(ValueError), atomic_path(target) as tmp:
        assert tmp.suffix == ".json"
        tmp.write_text("garbage")
        raise ValueError
    assert target.read_text().strip().startswith("{")


@pytest.mark.parametrize("name", ["labels.nii.gz", "labels.nii"])
def test_label_map_round_trip_is_identical_and_nibabel_reads_it(tmp_path, name):
    import nibabel as nib
    import numpy as np

    from biofoot.io.nifti import LPS_TO_RAS, read_labels, write_labels

    rng = np.random.default_rng(0)
    labels = rng.integers(0, 20, size=(7, 9, 11)).astype(np.uint8)
    affine = np.array([[0, 0, 0.5, -10], [0, 0.7, 0, 3], [1.5, 0, 0, 7], [0, 0, 0, 1]])
    write_labels(tmp_path / name, labels, affine)
    back, aff = read_labels(tmp_path / name)
    np.testing.assert_array_equal(back, labels)
    np.testing.assert_allclose(aff, affine)
    img = nib.load(tmp_path / name)  # what 3D Slicer sees: RAS affine, label intent
    np.testing.assert_array_equal(np.asarray(img.dataobj), labels)
    np.testing.assert_allclose(img.affine, LPS_TO_RAS @ affine)
    assert img.header.get_intent()[0] == "label"
