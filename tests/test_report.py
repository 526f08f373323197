"""``report.html``: pictures first, human names and units in tables, rendered by a real browser
(headless Chromium, where installed)."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from biofoot.post.report import Table, human, write_report
from biofoot.viz import rules

CHROMIUM = next(
    (p for p in (shutil.which("chromium"), shutil.which("chromium-browser")) if p), None
)


def test_human_names_and_units():
    assert human("peak_pressure_kPa") == ("peak pressure", "kPa")
    assert human("contact_area_mm2") == ("contact area", "mm²")
    assert human("dofs") == ("degrees of freedom", "")
    assert human("force_balance_rel_error") == ("force balance error (relative)", "")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    fig, ax = rules.new_figure(6, 3, dpi=80)
    im = ax.imshow(np.ones((10, 20)), cmap="autumn", vmin=0, vmax=1)  # pure yellow (1, 1, 0)
    ax.set(xlabel="x (mm)", ylabel="y (mm)")
    rules.colour_bar(fig, im, ax, rules.colour_range(np.ones(3)), "value", "mm")
    rules.save(fig, d / "first.png", dpi=80)
    path = write_report(
        d / "report.html",
        "test case",
        {
            "Plantar pressure": {"peak_pressure_kPa": 233.59, "contact_area_mm2": 4342.7},
            "Materials by region": Table(
                ("region", "material", "E (MPa)", "ν"), [("soft tissue", "soft_tissue", 0.45, 0.45)]
            ),
        },
        {"A yellow picture": "first.png"},
        {"case file": "[case]\nname = 't'\n"},
        ["stage segment: method 'truth'"],
    )
    return path


def test_pictures_come_before_tables_and_keys_read_as_words(report):
    text = report.read_text()
    assert text.index("<img") < text.index("<table")
    assert "peak pressure" in text and "<td>kPa</td>" in text
    assert (
        "peak_pressure_kPa" not in text and "{" not in text.split("<style>")[1].split("</style>")[1]
    )
    assert "<th>E (MPa)</th>" in text


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed")
def test_report_renders_in_a_real_browser(report, tmp_path):
    from PIL import Image

    shot = tmp_path / "shot.png"
    cmd = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--hide-scrollbars",
        f"--user-data-dir={tmp_path / 'profile'}",
        "--window-size=1000,1400",
        f"--screenshot={shot}",
        report.as_uri(),
    ]
    subprocess.run(cmd, capture_output=True, timeout=120, check=True)
    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    assert img.shape[:2] == (1400, 1000)
    yellow = (img[..., 0] > 230) & (img[..., 1] > 230) & (img[..., 2] < 40)
    rows = np.flatnonzero(yellow.any(axis=1))
    assert yellow.sum() > 20_000  # the picture loaded (not a broken-image icon)
    assert rows.min() < 500  # and it is near the top of the page, before the tables
    dom = subprocess.run(
        [*cmd[:6], "--dump-dom", report.as_uri()], capture_output=True, text=True, timeout=120
    ).stdout
    assert "<td>peak pressure</td>" in dom and "<td>kPa</td>" in dom
