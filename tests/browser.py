"""Headless Chromium for the page tests: Debian's ``chromium`` driven by Playwright, every
network request refused and recorded, console errors collected."""

from __future__ import annotations

import shutil
from contextlib import contextmanager
from pathlib import Path

import pytest

#: Where Debian's package puts the browser.
CHROMIUM = "/usr/bin/chromium"
_FLAGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def chromium_path() -> str:
    """The browser, or a test failure that says how to install it (never a skip)."""
    found = CHROMIUM if Path(CHROMIUM).exists() else shutil.which("chromium")
    if not found:
        pytest.fail(
            "headless Chromium is needed for the page tests: install Debian's package "
            "(apt-get install chromium; .ci/run does) so that /usr/bin/chromium exists"
        )
    return found


@contextmanager
def offline_page(path: Path, viewport=(1400, 1000)):
    """``(page, problems)``: the file ``path`` opened in headless Chromium with the network
    off; ``problems`` collects console errors, page errors and every request that was not
    for the file itself, a file beside it (the report's one copy of Plotly) or a ``data:`` URL
    (each refused)."""
    from playwright.sync_api import sync_playwright

    problems: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium_path(), args=_FLAGS)
        try:
            context = browser.new_context(
                offline=True, viewport={"width": viewport[0], "height": viewport[1]}
            )

            folder = path.resolve().parent.as_uri() + "/"

            def refuse(route):
                url = route.request.url
                beside = url.startswith(folder) and "/" not in url[len(folder) :]
                if url.startswith("data:") or url == path.resolve().as_uri() or beside:
                    route.continue_()  # the page, and a file of its own folder (a library)
                else:
                    problems.append(f"network request: {url}")
                    route.abort()

            context.route("**/*", refuse)
            page = context.new_page()
            page.on(
                "console",
                lambda m: (
                    problems.append(f"console {m.type}: {m.text}")
                    if m.type in ("error", "warning")
                    else None
                ),
            )
            page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
            page.goto(path.resolve().as_uri())
            page.wait_for_load_state("load")
            yield page, problems
        finally:
            browser.close()


def wait_until(page, expression: str, timeout_s: float = 30.0):
    """Poll ``expression`` in the page until it is truthy (Playwright's ``wait_for_function``
    evaluates its predicate with ``eval``, which the pages' Content-Security-Policy refuses;
    ``page.evaluate`` goes through the debugger and is not refused)."""
    import time

    deadline = time.monotonic() + timeout_s
    while True:
        value = page.evaluate(expression)
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"never true in the page: {expression}")
        time.sleep(0.05)
