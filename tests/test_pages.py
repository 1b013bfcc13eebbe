"""The offline pages: report.html holds the numbers of the report's CSVs, and both it and the
stage explorer open in headless Chromium with the network off, without console errors, and
respond to their controls.  Screenshots go to the test's folder (and were looked at)."""

from __future__ import annotations

import html

import numpy as np
import pandas as pd
import pytest
from browser import offline_page, wait_until

from dbnslam import compare, datasets, ekf
from dbnslam.compare.report_html import PER_STEP_COLUMNS, report_data
from dbnslam.errors import DbnslamError
from dbnslam.explorer_page import write_explorer_page
from dbnslam.webpage import read_page_data


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    data = datasets.load("loop")
    cmp = compare.compare(data, ("ekf", "isam2", "batch"), progress=False)
    return compare.write_report(cmp, tmp_path_factory.mktemp("r") / "report", progress=False)


def test_the_page_holds_the_numbers_of_the_csvs(report):
    page = report_data(report / "report.html")
    summary = pd.read_csv(report / "summary.csv", keep_default_na=True)
    assert page["summary"]["columns"] == list(summary.columns)
    for row, (_, want) in zip(page["summary"]["rows"], summary.iterrows(), strict=True):
        for got, value in zip(row, want, strict=True):
            if isinstance(value, float) and np.isnan(value):
                assert got is None
            elif isinstance(value, float | np.floating | int | np.integer):
                assert float(got) == float(value)  # exact: both are the double's repr
            else:
                assert str(got) == str(value)
    per_step = pd.read_csv(report / "per_step.csv")
    for name, group in per_step.groupby("estimator", sort=False):
        for column in PER_STEP_COLUMNS:
            np.testing.assert_array_equal(page["per_step"][name][column], group[column])
    landmarks = pd.read_csv(report / "landmarks.csv")
    for name, group in landmarks.groupby("estimator", sort=False):
        np.testing.assert_array_equal(page["landmarks"][name]["x"], group["x"])


def test_the_page_loads_nothing_from_elsewhere(report):
    text = (report / "report.html").read_text(encoding="utf-8")
    # one script file, the folder's own copy of Plotly; no link, no image from anywhere
    assert text.count("<script src") == 1 and '<script src="plotly.min.js">' in text
    assert "<link" not in text and '<img src="http' not in text
    assert (report / "plotly.min.js").stat().st_size > 1e6
    assert "default-src 'none'" in html.unescape(text)  # and its policy forbids the network


@pytest.mark.slow
def test_the_victoria_park_page_stays_within_its_budget(tmp_path):
    data = datasets.load("victoria-park")
    est = ekf.run(data).estimate()  # three estimates of its size, as compare's default has
    external = {name: est.renamed(name) for name in ("ekf", "isam2", "batch")}
    cmp = compare.compare(data, (), external=external, progress=False)
    from dbnslam.compare.report_html import html_report

    size = len(html_report(cmp).encode("utf-8"))  # Plotly is the folder's, not the page's
    assert size < 3e6, f"{size / 1e6:.1f} MB"


@pytest.mark.slow
def test_the_report_opens_offline_and_its_switches_hide_an_estimator(report, tmp_path):
    with offline_page(report / "report.html") as (page, problems):
        wait_until(page, "document.getElementById('trajectory-plot').data !== undefined")
        page.screenshot(path=str(tmp_path / "report.png"), full_page=True)
        assert problems == []
        rows = page.eval_on_selector_all(
            "#summary tbody tr", "rs => rs.map(r => r.dataset.estimator)"
        )
        assert rows == ["ekf", "isam2", "batch"]
        # the verdict beside the name, its reason the cell's tooltip (issue 38)
        heads = page.eval_on_selector_all("#summary th", "ths => ths.map(t => t.textContent)")
        assert heads[:2] == ["estimator", "verdict"]
        reasons = pd.read_csv(report / "summary.csv", index_col=0)["verdict_reason"]
        tip = page.get_attribute("#summary tbody tr:first-child td:nth-child(2)", "title")
        assert tip == reasons["ekf"]
        lines = (
            "id => document.getElementById(id).data.filter(t => t.meta === 'isam2')"
            ".map(t => t.visible)"
        )
        assert all(v in (None, True) for v in page.evaluate(f"({lines})('nees-plot')"))
        page.click("input[data-estimator=isam2]")
        assert page.evaluate(f"({lines})('nees-plot')") == [False]
        assert set(page.evaluate(f"({lines})('trajectory-plot')")) == {False}
        rows = page.eval_on_selector_all(
            "#summary tbody tr", "rs => rs.map(r => r.dataset.estimator)"
        )
        assert rows == ["ekf", "batch"]
        column = page.evaluate(
            "Array.from(document.querySelectorAll('#summary th'))"
            ".findIndex(th => th.textContent.trim().replace(/[▲▼]/g, '').trim() === 'ate_rmse')"
        )
        assert column >= 0
        page.click(f"#summary th:nth-child({column + 1})")  # ate_rmse, ascending
        shown = page.eval_on_selector_all(
            "#summary tbody tr", "rs => rs.map(r => r.dataset.estimator)"
        )
        ate = pd.read_csv(report / "summary.csv", index_col=0)["ate_rmse"]
        assert shown == list(ate.drop("isam2").sort_values().index)
        page.fill("#step-slider", "10")
        page.dispatch_event("#step-slider", "input")
        centre = page.evaluate(
            "document.getElementById('trajectory-plot').data.filter(t => t.meta === 'ekf')"
            ".filter(t => t.mode === 'markers' && t.x.length === 1)[0].x[0]"
        )
        per_step = pd.read_csv(report / "per_step.csv")
        want = per_step[(per_step.estimator == "ekf") & (per_step.step == 10)]["x"].item()
        assert centre == want
        page.screenshot(path=str(tmp_path / "report_toggled.png"), full_page=True)
        assert problems == []


@pytest.fixture(scope="module")
def explorer(tmp_path_factory):
    return write_explorer_page("dissertation", tmp_path_factory.mktemp("e") / "explorer.html")


def test_the_explorer_page_holds_the_steppers_states(explorer):
    stages = read_page_data(explorer)["stages"]
    views = list(ekf.Stepper(datasets.load("dissertation")))
    assert len(stages) == len(views)
    for stage, view in zip(stages, views, strict=True):
        assert (stage["stage"], stage["step"]) == (str(view.stage), view.step)
        assert stage["landmark_ids"] == view.landmark_ids.tolist()
        np.testing.assert_allclose(stage["mean"], view.joint.mean, rtol=0, atol=1e-12)
        np.testing.assert_allclose(stage["cov"], view.joint.cov, rtol=0, atol=1e-12)


def test_the_explorer_page_refuses_what_it_cannot_draw(tmp_path, monkeypatch):
    import dbnslam.explorer_page as explorer_page

    count = len(list(ekf.Stepper(datasets.load("dissertation"))))
    monkeypatch.setattr(explorer_page, "MAX_STAGES", count - 1)
    with pytest.raises(DbnslamError, match=rf"has {count} stages, more than one page holds"):
        write_explorer_page("dissertation", tmp_path / "a.html")
    monkeypatch.undo()
    with pytest.raises(DbnslamError, match="unknown world 'moon'"):
        write_explorer_page("moon", tmp_path / "a.html")
    most = datasets.simulate("dissertation", seed=0).num_steps
    with pytest.raises(DbnslamError, match=rf"steps must be a whole number in 1\.\.{most}, got 9"):
        write_explorer_page("dissertation", tmp_path / "a.html", steps=9)
    mine = tmp_path / "mine.html"
    mine.write_text("<html>my page</html>")
    with pytest.raises(DbnslamError, match="mine.html: exists and is not a file dbnslam wrote"):
        write_explorer_page("dissertation", mine)
    assert mine.read_text() == "<html>my page</html>"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine.html"]


@pytest.mark.slow
def test_the_explorer_opens_offline_and_steps_one_stage(explorer, tmp_path):
    stages = read_page_data(explorer)["stages"]
    with offline_page(explorer) as (page, problems):
        assert page.inner_text("#title") == stages[0]["title"]
        first = page.get_attribute("#panel-scene", "src")
        page.click("#next")
        assert page.inner_text("#title") == stages[1]["title"]
        assert page.input_value("#slider") == "1"
        assert page.get_attribute("#panel-scene", "src") == stages[1]["images"]["scene"] != first
        page.click("#previous")
        assert page.inner_text("#title") == stages[0]["title"]
        page.fill("#slider", str(len(stages) - 1))
        page.dispatch_event("#slider", "input")
        assert page.inner_text("#title") == stages[-1]["title"]
        page.select_option("#dbn-view", "moral")
        assert page.get_attribute("#panel-dbn", "src") == stages[-1]["images"]["dbn-moral"]
        page.screenshot(path=str(tmp_path / "explorer.png"), full_page=True)
        assert problems == []


def test_report_data_refuses_what_is_not_a_report_with_the_toolkits_error(tmp_path, report):
    # a plain page, a missing file, a damaged data block and the explorer's page (a page of
    # the toolkit, but not a report): each a PageError naming the file, never a bare error
    from dbnslam.errors import PageError

    plain = tmp_path / "plain.html"
    plain.write_text("<html><body>hello</body></html>", encoding="utf-8")
    damaged = tmp_path / "damaged.html"
    text = (report / "report.html").read_text(encoding="utf-8")
    start = text.index('id="dbnslam-data">') + len('id="dbnslam-data">')
    damaged.write_text(text[:start] + "{not json" + text[start + 40 :], encoding="utf-8")
    explorer = write_explorer_page(out=tmp_path / "explorer.html", steps=2, progress=False)
    for path in (plain, tmp_path / "missing.html", damaged, explorer):
        with pytest.raises(PageError, match=str(path.name)):
            report_data(path)
