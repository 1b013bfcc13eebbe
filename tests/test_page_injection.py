"""No string of the data runs as script in a page, loads anything, or is shown other than as
typed: report.html and the stage explorer built with 30+ injection payloads in every name field,
opened in headless Chromium with a sentinel that any payload would set."""

from __future__ import annotations

import html
import re
from dataclasses import replace
from html.parser import HTMLParser

import pytest
from browser import offline_page, wait_until
from markdown_it import MarkdownIt

from dbnslam import compare, datasets, ekf
from dbnslam.explorer_page import write_explorer_page

#: Every payload, if it ran, would set window.__pwned (or load from evil.example, which the
#: browser helper records as a problem).
S = "window.__pwned=1"
PAYLOADS = [
    f"<script>{S}</script>",
    f"<img src=x onerror={S}>",
    f'<img src="x" onerror="{S}">',
    f"<svg onload={S}>",
    f"<svg><script>{S}</script></svg>",
    f'"><img src=x onerror={S}>',
    f"'><svg/onload={S}>",
    f"</script><script>{S}</script>",
    f"</title><script>{S}</script>",
    '<iframe src="javascript:parent.__pwned=1">',
    f"javascript:{S}",
    f'<a href="javascript:{S}">link</a>',
    "<style>body{display:none}</style>",
    "<style>@import url(http://evil.example/x.css);</style>",
    '<link rel="stylesheet" href="http://evil.example/x.css">',
    f"<body onload={S}>",
    f"<details open ontoggle={S}>",
    f"<input autofocus onfocus={S}>",
    f"<video><source onerror={S}></video>",
    f'<object data="javascript:{S}"></object>',
    f'<embed src="javascript:{S}">',
    f"<math><mtext><img src=x onerror={S}></mtext></math>",
    "<img src=http://evil.example/pixel.png>",
    '<base href="http://evil.example/">',
    '<meta http-equiv="refresh" content="0;url=http://evil.example/">',
    '<form action="http://evil.example/"><button>go</button></form>',
    f"<scr<script>ipt>{S}</scr</script>ipt>",
    f"&lt;img src=x onerror={S}&gt;",
    "<!-- an open comment",
    "--> a closing one",
    "${" + S + "}",
    "{{constructor.constructor('" + S + "')()}}",
    "\u202eevil right-to-left override",  # Trojan Source
    "zero\u200bwidth and \u2028line\u2029separators",
    "\"quotes' & <b>bold</b> ampersands",
]


def _report(tmp_path):
    data = replace(datasets.load("loop").prefix(20), name=PAYLOADS[0] + " " + PAYLOADS[5])
    est = ekf.run(data).estimate("x")
    external = {p: est.renamed(p) for p in PAYLOADS}
    cmp = compare.compare(data, ("ekf",), external=external, progress=False)
    return compare.write_report(cmp, tmp_path / "report", progress=False)


class _Tags(HTMLParser):
    """The tags and attributes of rendered HTML."""

    def __init__(self):
        super().__init__()
        self.tags, self.attributes = set(), set()

    def handle_starttag(self, tag, attrs):
        self.tags.add(tag)
        self.attributes.update(name for name, _ in attrs)


def test_the_payloads_never_reach_report_md_as_markup(tmp_path):
    text = (_report(tmp_path) / "report.md").read_text(encoding="utf-8")
    # rendered as CommonMark with raw HTML allowed (what a Markdown viewer does with a file)
    rendered = MarkdownIt("commonmark", {"html": True}).enable("table").render(text)
    tags = _Tags()
    tags.feed(rendered)
    markdown = {"h1", "h2", "h3", "p", "ul", "ol", "li", "pre", "code", "em", "strong", "a"}
    assert tags.tags <= markdown | {"img", "table", "thead", "tbody", "tr", "th", "td"}
    assert tags.attributes <= {"src", "alt", "href", "style"}  # figures, links, alignment
    assert "javascript:" not in " ".join(re.findall(r'(?:src|href)="([^"]*)"', rendered))
    # the names are there, shown as typed (entities outside code, literal inside it)
    assert html.unescape(rendered).count(PAYLOADS[0]) >= 2


@pytest.mark.slow
def test_no_payload_runs_in_the_report_and_each_name_is_shown_as_typed(tmp_path):
    out = _report(tmp_path)
    with offline_page(out / "report.html") as (page, problems):
        wait_until(page, "document.getElementById('trajectory-plot').data !== undefined")
        page.screenshot(path=str(tmp_path / "injection.png"), full_page=True)
        assert page.evaluate("window.__pwned === undefined")
        rows = page.eval_on_selector_all(
            "#summary tbody td:first-child", "c => c.map(x => x.textContent)"
        )
        # the names as typed in the table, invisible and bidirectional controls shown as
        # escapes (a right-to-left override reversed the verdicts' text after its name)
        shown = [p.replace("\u202e", "\\u202e") for p in PAYLOADS]
        shown[-2] = "zero\\u200bwidth and \\u2028line\\u2029separators"
        assert rows[-len(PAYLOADS) :] == shown
        labels = page.eval_on_selector_all("#toggles label", "l => l.map(x => x.textContent)")
        assert labels[-len(PAYLOADS) :] == shown
        assert PAYLOADS[0] in page.inner_text("#heading")
        legend = page.eval_on_selector_all(
            "#nees-plot .legendtext", "l => l.map(x => x.textContent)"
        )
        assert set(PAYLOADS[:8]) <= set(legend)  # the plot's legend shows them as typed too
        # switching every estimator off and on again runs nothing either
        page.evaluate("document.querySelectorAll('#toggles input').forEach(b => b.click())")
        page.evaluate("document.querySelectorAll('#toggles input').forEach(b => b.click())")
        page.wait_for_timeout(1500)  # the redraws those clicks started end (or fail) meanwhile
        assert page.evaluate("window.__pwned === undefined")
        assert page.evaluate("getComputedStyle(document.body).display") != "none"
        assert problems == []


@pytest.mark.slow
def test_no_payload_runs_in_the_explorer(tmp_path):
    data = replace(datasets.load("dissertation"), name=" ".join(PAYLOADS[:12]))
    out = write_explorer_page(data, tmp_path / "explorer.html", steps=1)
    with offline_page(out) as (page, problems):
        assert page.evaluate("window.__pwned === undefined")
        assert " ".join(PAYLOADS[:12]) in page.inner_text("h1")
        page.click("#next")
        assert page.evaluate("window.__pwned === undefined")
        assert problems == []
