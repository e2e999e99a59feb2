"""The benchmark report as a reader sees it.

A small benchmark (kinematic observer on synthetic drives, plus a copy of its results under
an observer name full of Markdown and HTML syntax) is written with ``write_report``; then
``report.html`` is parsed (every PNG of the folder embedded once with its caption, every table
rectangular, no Markdown syntax left in the text) and loaded in headless Chromium (every rule of
tests/report_rules.py, the rendered ones included; a screenshot of the page is written next
to the report).
"""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread
from tests.conftest import turning_recording
from tests.report_rules import (
    CAPTION_START,
    Page,
    check_report,
    checking_save,
    chromium,
    headless,
    png_size,
    read_page,
)

from sideslip.evaluation import SeededEvaluation, score, split_recordings
from sideslip.evaluation.benchmark import BenchmarkConfig, run_benchmark
from sideslip.observers import Estimate
from sideslip.report.document import markdown, write_report
from sideslip.vehicle.presets import get_vehicle

#: Names that hold Markdown and HTML syntax: they must come out as plain text.
ODD_RECORDING = "drive|1 *fast* _a_ <b>x</b> &amp; `c` [l](u) \\ # ~"
ODD_OBSERVER = "odd|obs **b** <i>&lt;</i> `k` ![x](y)"
#: σ of the odd observer's errors, rad: its σ is calibrated by construction.
ODD_SIGMA_RAD = 2e-3


def _recordings(dynamic_only: bool) -> list:
    """30 s blocks below 0.5 g (15 m/s) and above it (20 m/s), 90 s per recording."""
    recs = []
    speeds = [20.0] * 6 if dynamic_only else [15.0, 20.0] * 4
    for i, v in enumerate(speeds):
        r = turning_recording(n=4500, v_mps=v, seed=i, name=f"drive-{i}")
        meta = r.meta.replace(mu=1.0 if i % 2 else 0.3, scenario="city" if v < 18 else "circle")
        if i == 1:
            meta = meta.replace(name=ODD_RECORDING)
        recs.append(type(r)(r.t_s, {c: r[c] for c in r.names}, meta))
    return recs


def _odd_results(res, seeds: tuple[int, ...]) -> SeededEvaluation:
    """An observer with a calibrated σ over ``seeds``: e ~ N(0, σ²) with σ stated exactly."""
    split = split_recordings(res.recordings, res.config.protocol.split)
    runs = []
    for k in seeds:
        rng = np.random.default_rng(k)
        ests = [Estimate(r.t_s, r["beta_ref_rad"] + ODD_SIGMA_RAD * rng.standard_normal(len(r)),
                         np.full(len(r), ODD_SIGMA_RAD)) for r in res.recordings]
        runs.append(score(ODD_OBSERVER, split, ests, config=res.config.protocol,
                          timings=res.timings["kinematic"]))
    return SeededEvaluation(ODD_OBSERVER, seeds, tuple(runs))


#: (figure file, legend box, axes box) of every legend that overlaps an axes, over the builds.
LEGEND_OVERLAPS: list[tuple[str, object, object]] = []
#: Legends seen in the figures the builds wrote.
LEGENDS_SEEN: list[str] = []


def _build(tmp: Path, dynamic_only: bool) -> tuple[Path, list[Path]]:
    cfg = BenchmarkConfig(preset="quick", observers=("kinematic",), n_seeds=2)
    res = run_benchmark(_recordings(dynamic_only), get_vehicle("stadtpilot-a6"), cfg,
                        data_info={"source": "synthetic drives <test> | *"})
    # a second observer with a calibrated σ over two seeds, an odd name and fitted parameters
    res.results[ODD_OBSERVER] = _odd_results(res, (0, 1))
    for d in (res.per_mu, res.timings):
        d[ODD_OBSERVER] = d["kinematic"]
    res.observer_info[ODD_OBSERVER] = {
        "config": {"tire": "linear", "substeps": 4},
        "params": {"stiffness_front_npr": 8.0e4, "sigma_ay_mps2": 0.5, "mu": 1.0},
        "fit": {"tuned": True, "tuned_parameters": ["stiffness_front_npr"],
                "optimizer": "Nelder-Mead", "objective": "mae", "n_evaluations": 10}}
    out = tmp / "report"
    from sideslip.report import figures

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(figures, "_save", checking_save(figures._save, LEGENDS_SEEN, LEGEND_OVERLAPS))
        write_report(res, out)
    return out, sorted(out.glob("*.png"))


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Path]]:
    return _build(tmp_path_factory.mktemp("report"), dynamic_only=False)


@pytest.fixture(scope="module")
def dynamic_report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Path]]:
    return _build(tmp_path_factory.mktemp("report-dyn"), dynamic_only=True)


# ------------------------------------------------------------------------ structure
def _page(out: Path) -> Page:
    return read_page(out)


def test_every_png_of_the_folder_is_embedded_once_with_its_caption(report):
    out, pngs = report
    page = _page(out)
    assert len(pngs) == 8  # Figs. 3, 4, 6, 7, 8, 9, the |ay| bins and the reliability
    embedded = [base64.b64decode(i["src"].split(",", 1)[1]) for i in page.images
                if i["src"].startswith("data:image/png;base64,")]
    assert len(embedded) == len(page.images), "an image is not embedded"
    for png in pngs:
        data = png.read_bytes()
        hits = [i for i, e in zip(page.images, embedded, strict=True) if e == data]
        assert len(hits) == 1, f"{png.name} embedded {len(hits)} times"
        start = next(v for k, v in CAPTION_START.items() if png.name.startswith(k))
        assert hits[0]["alt"].startswith(start), (png.name, hits[0]["alt"])
        assert hits[0]["caption"] == hits[0]["alt"], (png.name, hits[0])


def test_every_table_row_has_its_headers_cell_count(report, dynamic_report):
    for out, _ in (report, dynamic_report):
        page = _page(out)
        assert len(page.tables) >= 6
        for t in page.tables:
            assert t and t[0], "empty table"
            for row in t[1:]:
                assert len(row) == len(t[0]), (t[0], row)
        bins = next(t for t in page.tables if t[0][0] == "|ay| (g)")
        assert bins[0][-1] == "n" and all(re.fullmatch(r"\d\.\d–\d\.\d", r[0]) for r in bins[1:])


def test_names_come_out_as_text_and_no_markdown_is_left(report):
    out, _ = report
    page = _page(out)
    text = "".join(page.text)
    assert ODD_RECORDING in text and "synthetic drives <test> | *" in text
    headers = [c for t in page.tables for c in t[0]]
    assert headers.count(ODD_OBSERVER) >= 6  # Tables II-IV, the bins (MAE, σ), the surfaces
    assert ODD_OBSERVER in page.headings  # its settings
    rest = text.replace(ODD_RECORDING, "").replace(ODD_OBSERVER, "")
    rest = rest.replace("synthetic drives <test> | *", "")
    for stray in ("![", "](", "`", "**", "|---", "\\", "&amp;", "&lt;", "<b>", "<i>"):
        assert stray not in rest, f"{stray!r} in the text of report.html"
    for line in (s.strip() for s in text.splitlines()):
        assert not re.match(r"(#+|[-*+]|\d+\.) ", line), f"Markdown block syntax: {line!r}"
        assert not (line.startswith("|") and line.endswith("|") and line.count("|") > 2), line


def test_observer_settings_are_tables_not_json(report):
    out, _ = report
    page = _page(out)
    text = "".join(page.text)
    assert '"config"' not in text and '"params"' not in text
    kinds = [k for k, _ in page.order]
    i = page.order.index(("h3", ODD_OBSERVER))
    t = page.tables[int(page.order[kinds.index("table", i)][1])]
    assert t[0] == ["parameter", "value", "unit", "how it was set"]
    rows = {r[0]: r[1:] for r in t[1:]}
    stiff = next(v for k, v in rows.items() if "stiffness" in k)
    assert stiff == ["8e+04", "N/rad", "tuned"]
    assert next(v for k, v in rows.items() if "ay" in k)[1:] == ["m/s²", "fixed (default or vehicle)"]
    assert json.loads((out / "results.json").read_text())["observer_info"][ODD_OBSERVER]


def test_a_data_set_without_normal_maneuver_says_why(dynamic_report):
    out, pngs = dynamic_report
    page = _page(out)
    assert not any(p.name.startswith("fig6_") for p in pngs) and len(pngs) == 7
    i = page.order.index(("h2", "Table III — normal maneuver"))
    section = page.order[i + 1:page.order.index(("h2", "Table IV — dynamic maneuver"))]
    assert [k for k, _ in section] == ["p"], section  # an explanation, no empty table
    assert "No normal maneuver" in section[0][1] and "0.5 g" in section[0][1]
    text = "".join(page.text)
    assert get_vehicle("stadtpilot-a6").source in text  # the vehicle and its source
    assert "Fig. 6 is not drawn" in text


def _table_after(page: Page, heading: str) -> list[list[str]]:
    i = page.order.index(("h2", heading))
    kind, idx = next(x for x in page.order[i:] if x[0] == "table")
    return page.tables[int(idx)]


def test_tail_errors_and_sigma_scores_are_tabled_with_seed_ranges(report):
    out, _ = report
    page = _page(out)
    t = _table_after(page, "Tail errors and stated σ, whole test set")
    assert t[0][:9] == ["observer", "MAE (mrad)", "RMSE (mrad)", "P95 (mrad)", "max (mrad)",
                        "n", "cov 1σ", "cov 2σ", "NLL"]
    rows = {r[0]: dict(zip(t[0], r, strict=True)) for r in t[1:]}
    js = json.loads((out / "results.json").read_text())
    odd = js["observers"][ODD_OBSERVER]["overall"]
    lo, hi = odd["range"]["coverage_1sigma"]
    se = odd["coverage_1sigma_se"]
    assert odd["n_blocks"] >= 2 and 0 < se < 0.2
    assert rows[ODD_OBSERVER]["cov 1σ"] == (f"{odd['coverage_1sigma']:.2f} [{lo:.2f}, {hi:.2f}]"
                                            f" ± {se:.2f}")
    # a negative value and its range: the minus sign U+2212, the range [min, max]
    nll = odd["nll"]
    assert nll < 0 and re.fullmatch(r"−\d+\.\d\d \[−\d+\.\d\d, −\d+\.\d\d\]",
                                    rows[ODD_OBSERVER]["NLL"]), rows[ODD_OBSERVER]["NLL"]
    lo, hi = odd["range"]["nll"]
    assert rows[ODD_OBSERVER]["NLL"] == f"−{-nll:.2f} [−{-lo:.2f}, −{-hi:.2f}]"
    cells = [c for t in page.tables for r in t[1:] for c in r[1:]]
    assert not [c for c in cells if re.search(r"(^|[\s\[(])-\d", c)], "a hyphen as minus"
    assert not [c for c in cells if re.search(r"\d–[−\d]", c) and "[" in c], "a range with –"
    # a calibrated Gaussian σ over some 10⁴ samples covers 0.683 ± 0.02 at ±1σ
    assert abs(odd["coverage_1sigma"] - 0.683) < 0.02
    assert abs(odd["coverage_2sigma"] - 0.954) < 0.01
    kin = js["observers"]["kinematic"]["overall"]
    assert rows["Kinematic (eq. 1)"]["P95 (mrad)"] == f"{kin['p95_mrad']:.2f}"
    bins = _table_after(page, "Coverage of the stated σ per |ay| bin (±1σ / ±2σ)")
    assert bins[0][0] == "|ay| (g)" and ODD_OBSERVER in bins[0]
    assert len(bins) - 1 == len(js["bins"][ODD_OBSERVER])
    text = "".join(page.text)
    assert "median over the seeds" in text and "Reference noise floor" in text
    assert "median over its seeds" in text  # which seed the figures draw, said


def test_a_bin_whose_coverage_misses_is_marked(report):
    out, _ = report
    js = json.loads((out / "results.json").read_text())
    b = js["bins"][ODD_OBSERVER][0]
    b.update(coverage_1sigma=0.5, coverage_2sigma=0.95)
    md = markdown(js, {}, preset="quick")
    line = next(x for x in md.splitlines() if x.startswith(f"| {b['ay_lo_g']:.1f}–")
                and "/" in x)
    assert "| 0.50† / 0.95 |" in line
    b.update(coverage_1sigma=0.68, coverage_2sigma=0.99)
    md = markdown(js, {}, preset="quick")
    line = next(x for x in md.splitlines() if x.startswith(f"| {b['ay_lo_g']:.1f}–")
                and "/" in x)
    assert "0.68 / 0.99†" in line
    assert "The reliability figure is not drawn" in md  # no figures were passed


def test_every_legend_lies_outside_every_axes(report, dynamic_report):
    # Figs. 6-9, the |ay| bins and the reliability figure of both builds have a legend
    assert len(LEGENDS_SEEN) >= 10, LEGENDS_SEEN
    assert not LEGEND_OVERLAPS, LEGEND_OVERLAPS


def test_rows_without_test_samples_are_left_out_with_a_sentence(report):
    out, _ = report
    js = json.loads((out / "results.json").read_text())
    first = next(iter(js["per_mu"]))
    for n in js["per_mu"]:
        assert "wet" not in js["per_mu"][n]  # the drives are dry and snow
        js["per_mu"][n]["wet"] = {"mae_mrad": None, "n": 0}
    js["bins"][first][-1]["n"] = 0
    empty_bin = f"{js['bins'][first][-1]['ay_lo_g']:.1f}–{js['bins'][first][-1]['ay_hi_g']:.1f}"
    md = markdown(js, {}, preset="quick")
    assert not re.search(r"^\| wet \|", md, re.MULTILINE)
    assert "Left out, no scored test sample (n = 0): the road surfaces wet." in md
    assert not re.search(rf"^\| {empty_bin} \|", md, re.MULTILINE)
    assert f"the \\|ay\\| bins {empty_bin} g." in md
    # the surfaces with samples are still there
    assert re.search(r"^\| dry \|", md, re.MULTILINE) and re.search(r"^\| snow \|", md,
                                                                     re.MULTILINE)


def test_every_observer_has_complete_settings_and_missing_paper_figures_are_named(report):
    out, _ = report
    js = json.loads((out / "results.json").read_text())
    tcn = {"channels": ["ay_mps2"], "best_epoch": 3, "n_train": 10, "n_validation": 2,
           "config": {"preset": "paper", "channels": 32, "kernel": 3,
                      "dilations": [1, 2, 4, 8, 16, 32], "head": [32], "window_len": 384,
                      "symmetric": True, "ekf_features": True, "epochs": 60, "lr": 0.002}}
    js["observers"]["hybrid-tcn"] = js["observers"]["kinematic"]
    js["observer_info"]["hybrid-tcn"] = tcn
    for k in ("bins", "per_mu", "timings"):
        js[k]["hybrid-tcn"] = js[k]["kinematic"]
    md = markdown(js, {}, preset="quick")
    settings = md[md.index("## Observer settings"):]
    i = settings.index("### Kinematic")
    kin = settings[i:settings.index("\n### ", i)]
    assert "atan(l\\_r·tan δ / (l\\_f + l\\_r))" in kin and "steer\\_angle\\_rad" in kin
    assert "| CoG to front axle l\\_f |" in kin and "| CoG to rear axle l\\_r |" in kin
    assert "| m |" in kin
    t = settings[settings.index("### hybrid-tcn"):]
    for row in ("| conv kernel size | 3 |", "| conv dilations | 1, 2, 4, 8, 16, 32 | samples |",
                "| conv channels | 32 |", "| training window | 384 | samples |",
                "| receptive field (causal window) | 127 (2.54 s at 50 Hz) | samples |",
                "| mirror-symmetric, β(S·x) = −β(x) | yes |", "| learning rate | 0.002 |"):
        assert row in t, row
    assert "Fig. 5" in md and "not results of data" in md


# ------------------------------------------------------------------------ browser
def _chromium() -> str:
    if (path := chromium()) is None:
        pytest.skip("no Chromium on this machine (Debian: apt-get install chromium; .ci/run "
                    "installs it)")
    return path


def test_chromium_shows_every_figure_and_rectangular_tables(report, tmp_path):
    browser = _chromium()
    out, pngs = report
    # every rule of report_rules, the rendered ones included (images decode to their PNG's
    # size, rendered tables rectangular, no value wrapping inside its cell)
    assert check_report(out, browser) == []
    assert len(pngs) == 8

    shot = out / "report-screenshot.png"
    run = headless(browser, f"--screenshot={shot}", "--window-size=1280,4000",
                    (out / "report.html").as_uri())
    assert shot.is_file(), run.stderr[-2000:]
    w, h = png_size(shot.read_bytes())
    assert (w, h) == (1280, 4000)
    pixels = imread(shot)[..., :3]
    assert pixels.std() > 0.05, "the screenshot is a blank page"
