"""Picture rules on the figures of scan compare, fit and sweep: every text inside the canvas,
units on every axis and colour bar, data colour ranges (clipping marked) — checked on the
figure objects built from small synthetic inputs."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from biofoot.viz import rules


@pytest.fixture(autouse=True)
def _close_figures():
    import matplotlib.pyplot as plt

    yield
    plt.close("all")


def _assert_rules(fig):
    assert rules.texts_outside(fig) == []
    assert rules.colour_bar_problems(fig) == []


def _labels(fig) -> list[str]:
    return [t for ax in fig.axes for t in (ax.get_xlabel(), ax.get_ylabel()) if t]


def _foot_points(n: int = 400, seed: int = 0):
    """Points on an ellipsoid 250 x 100 x 80 mm and a signed distance (mm) on each."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    p = u * [125.0, 50.0, 40.0]
    d = 0.8 * u[:, 2] + 0.1 * rng.normal(size=n)
    return np.column_stack([p, d])


def test_compare_distance_map_is_symmetric_from_the_data_and_marks_a_spike():
    from biofoot.scan.compare import distance_figure

    pd = _foot_points()
    frame = (np.zeros(3), np.eye(3))
    fig = distance_figure(pd, frame, "scan")
    _assert_rules(fig)
    cb = next(ax._colorbar for ax in fig.axes if getattr(ax, "_colorbar", None))
    top = np.abs(pd[:, 3]).max()
    assert (cb.mappable.norm.vmin, cb.mappable.norm.vmax) == pytest.approx((-top, top))
    assert cb.extend == "neither"
    assert all("(mm)" in t for t in _labels(fig) if t)
    spiky = pd.copy()
    spiky[0, 3] = 25.0  # one stray point far off the reference
    fig = distance_figure(spiky, frame)
    _assert_rules(fig)
    cb = next(ax._colorbar for ax in fig.axes if getattr(ax, "_colorbar", None))
    assert cb.mappable.norm.vmax < 2.0 and cb.extend in ("max", "both")
    assert "max 25 clipped" in cb.ax.get_xlabel()


def test_compare_histogram_range_from_the_data():
    from biofoot.scan.compare import histogram_figure

    a, b = _foot_points(300, 1), _foot_points(300, 2)
    fig = histogram_figure({"a": a, "b": b})
    _assert_rules(fig)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "signed distance to reference (mm)"
    top = max(np.abs(a[:, 3]).max(), np.abs(b[:, 3]).max())
    edges = [p.get_path().vertices[:, 0] for p in ax.patches]
    assert min(e.min() for e in edges) == pytest.approx(-top)
    assert max(e.max() for e in edges) == pytest.approx(top)
    b[0, 3] = -30.0
    fig = histogram_figure({"a": a, "b": b})
    _assert_rules(fig)
    label = fig.axes[0].get_xlabel()
    assert "min -30" in label and label.endswith("clipped into the outer bins")


def _model(scale: float = 1.0, name: str = "foot"):
    import trimesh

    s = trimesh.creation.icosphere(2, radius=1.0)
    v = s.vertices * np.array([125.0, 50.0, 40.0]) * scale + [125.0, 0.0, 40.0]
    lm = {
        "pternion": np.array([0.0, 0.0, 40.0]),
        "mt1": np.array([180.0, -40.0, 20.0]),
        "mt5": np.array([165.0, 40.0, 20.0]),
        "instep": np.array([125.0, 0.0, 80.0]),
    }
    frame = SimpleNamespace(side="right", mirrored=False, length=250.0 * scale)
    return SimpleNamespace(
        vertices=v, faces=s.faces, landmarks=lm, name=name, kind="foot", frame=frame
    )


def test_fit_measurement_and_overlay_figures():
    from biofoot.fit.plots import measurement_figure, overlay_figure

    foot = _model()
    fig = measurement_figure(foot)
    _assert_rules(fig)
    assert _labels(fig) == ["x (mm)", "z (mm)", "x (mm)", "y (mm)"]
    blue = [ln for ax in fig.axes for ln in ax.lines if ln.get_color() == "b"]
    assert blue  # the ball girth was cut and drawn
    fig = overlay_figure(foot, _model(1.05, "last"))
    _assert_rules(fig)
    assert set(_labels(fig)) == {"y (mm)", "z (mm)"}
    assert all(len(ax.lines) >= 2 for ax in fig.axes)  # a foot and a last outline each


def test_fit_profiles_and_history_figures():
    from biofoot.fit.plots import history_figure, profiles_figure

    x = np.linspace(0, 250, 50)
    diffs = {"girth": 3 + np.sin(x / 40), "width": np.cos(x / 50), "height": -x / 100}
    fig = profiles_figure(x, diffs, "last - foot: index 87.0")
    _assert_rules(fig)
    assert _labels(fig) == ["x from the pternion (mm)", "last - foot (mm)"]
    dates = ["2024-01-05", "2024-06-11", "2025-02-20"]
    fig = history_figure(dates, [251.0, 252.5, 252.1], "foot_length")
    _assert_rules(fig)
    assert _labels(fig) == ["visit (date)", "foot_length (mm)"]


def test_sweep_figures_label_every_axis_with_a_unit(tmp_path, caplog):
    from biofoot.sweep.spec import Parameter
    from biofoot.sweep.table import axis_label, outputs_figure, tornado_figure, write_outputs

    params = (
        Parameter("insole_E", "materials.insole_soft.E", (0.15, 0.3, 0.6)),
        Parameter("load", "stages.solve.ground_reaction_N", (400.0, 600.0)),
    )
    outputs = {
        "peak_pressure_kPa": "solve.pressure.peak_pressure_kPa",
        "navicular_drop_mm": "solve.measures.navicular_drop_mm",
    }
    sweep = SimpleNamespace(name="demo", parameters=params, outputs=outputs)
    records = []
    for k, (e, f) in enumerate((e, f) for e in (0.15, 0.3, 0.6) for f in (400.0, 600.0)):
        out = {"peak_pressure_kPa": 200 * f / 500 / e**0.3, "navicular_drop_mm": 4 + f / 300}
        records.append(
            {
                "run": f"run_{k:03d}",
                "status": "ok",
                "values": {"insole_E": e, "load": f},
                "outputs": out,
            }
        )
    records.append({"run": "run_006", "status": "failed", "values": {"insole_E": 1.0, "load": 1.0}})
    assert axis_label("insole_E", "materials.insole_soft.E") == "insole_E (MPa)"
    assert axis_label("load", "stages.solve.ground_reaction_N") == "load (N)"
    fig = outputs_figure(sweep, records)
    _assert_rules(fig)
    assert fig.get_suptitle() == "sweep demo: 6 of 7 runs ok"
    assert all("(" in t and ")" in t for t in _labels(fig))
    assert len(_labels(fig)) == 8
    fig = tornado_figure(sweep, records)
    _assert_rules(fig)
    xl = [ax.get_xlabel() for ax in fig.axes]
    assert xl[0].startswith("peak_pressure_kPa (kPa)") and xl[1].startswith(
        "navicular_drop_mm (mm)"
    )
    bars = fig.axes[0].patches
    assert len(bars) == 2 and max(b.get_width() for b in bars) > 0
    with caplog.at_level("ERROR", logger="biofoot.viz.rules"):
        files = write_outputs(tmp_path, sweep, records)
    assert files["plots"] == "outputs_vs_parameters.png" and files["tornado"] == "tornado.png"
    assert (tmp_path / "tornado.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [r for r in caplog.records if "picture rule broken" in r.getMessage()]


def test_validate_skin_map_range_from_zero_or_symmetric_with_no_data_grey():
    import trimesh

    from biofoot.validate.run import skin_map_figure

    s = trimesh.creation.icosphere(2, radius=40.0)
    skin = SimpleNamespace(faces=s.faces, medial=np.array([0.0, 1.0, 0]), up=np.array([0, 0, 1.0]))
    mag = np.abs(s.vertices[:, 2]) / 20.0  # 0 .. 2 mm
    fig = skin_map_figure(s.vertices, skin, mag, "FE displacement |u| (mm)", "viridis", False)
    _assert_rules(fig)
    cb = next(ax._colorbar for ax in fig.axes if getattr(ax, "_colorbar", None))
    assert (cb.mappable.norm.vmin, cb.mappable.norm.vmax) == pytest.approx((0.0, 2.0))
    assert cb.ax.get_xlabel() == "FE displacement |u| (mm)"
    signed = s.vertices[:, 0] / 40.0
    signed[s.vertices[:, 1] > 30] = np.nan  # no scan there
    title = "Loaded scan - deformed skin (mm)"
    fig = skin_map_figure(s.vertices, skin, signed, title, "coolwarm", True)
    _assert_rules(fig)
    cb = next(ax._colorbar for ax in fig.axes if getattr(ax, "_colorbar", None))
    assert cb.mappable.norm.vmin == pytest.approx(-cb.mappable.norm.vmax)
    assert fig.get_suptitle() == title + "; grey: no data"
