"""Self-contained HTML pages: one file, everything inline (data, scripts, styles, images), so a
page opens from a USB stick on a lecture-hall machine with no network.

The numbers a page shows travel in one JSON block, ``<script type="application/json"
id="dbnslam-data">``, written with Python's float repr (every double reads back exactly), which a
test or a reader's script can take out again (:func:`read_page_data`).  The first lines carry a
``<!-- run: TOKEN -->`` comment naming the writer; it proves nothing: whether a page is the
toolkit's, and may be replaced, is its folder's record's to say (:mod:`dbnslam.owned`).
"""

from __future__ import annotations

import base64
import hashlib
import html
import io
import json
import math
import re
import secrets
from pathlib import Path

from .errors import PageError

__all__ = ["content_security_policy", "embedded_png", "page", "read_page_data", "to_json"]

_DATA = re.compile(r'<script type="application/json" id="dbnslam-data">(.*?)</script>', re.DOTALL)


def _finite_or_none(value):
    """JSON has no NaN: NaN and infinities become ``null`` (a missing value, as in the CSVs)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_or_none(v) for v in value]
    return value


def to_json(data) -> str:
    """``data`` as JSON safe inside a ``<script>`` element, NaN as ``null``: every ``<``, ``>``
    and ``&`` written as its ``\\u`` escape, so that no string (a name holding
    ``</script>``, ``<!--``) can end the element or start markup; ``json.loads`` reads the
    same values back."""
    text = json.dumps(_finite_or_none(data), separators=(",", ":"), allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def embedded_png(fig, dpi: int = 72) -> str:
    """A matplotlib figure as a ``data:`` URL of a PNG (closed after drawing)."""
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


def content_security_policy(scripts: list[str], libraries: tuple[str, ...] = ()) -> str:
    """The pages' policy: nothing from the network (``default-src 'none'``: no fetch, no
    frame, no font, no form target), scripts only the page's own (each inline ``script``
    allowed by its SHA-256, so an injected ``<script>`` or an inline event handler such as
    ``onerror=`` does not run) and the local ``libraries`` beside it, styles inline (Plotly
    styles its plots from script), images only ``data:`` and ``blob:`` URLs."""
    hashes = " ".join(
        "'sha256-" + base64.b64encode(hashlib.sha256(s.encode("utf-8")).digest()).decode() + "'"
        for s in scripts
    )
    local = " 'self' file:" if libraries else ""
    return (
        f"default-src 'none'; script-src {hashes}{local}; style-src 'unsafe-inline'; "
        "img-src data: blob:; base-uri 'none'; form-action 'none'"
    )


def page(
    title: str,
    body: str,
    data,
    script: str,
    style: str = "",
    head: str = "",
    libraries: tuple[str, ...] = (),
) -> str:
    """The whole page: ``body`` HTML (the toolkit's own markup, no data in it), ``data``
    embedded as JSON (:func:`to_json`), ``script`` run after both, ``head`` extra elements,
    ``style`` CSS, and ``libraries``: script files beside the page (relative names, such as
    the report folder's one copy of Plotly).  No element loads anything from the network,
    which the page's Content-Security-Policy also forbids (:func:`content_security_policy`)."""
    token = secrets.token_hex(8)
    code = f"\n{script}\n"
    policy = content_security_policy([code], libraries)
    scripts = "".join(f'<script src="{html.escape(lib)}"></script>\n' for lib in libraries)
    return (
        "<!DOCTYPE html>\n"
        f"<!-- run: {token} (written by dbnslam) -->\n"
        '<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f'<meta http-equiv="Content-Security-Policy" content="{html.escape(policy)}">\n'
        f"<title>{html.escape(title)}</title>\n"
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<style>{_STYLE}{style}</style>\n{scripts}{head}\n</head>\n<body>\n{body}\n"
        f'<script type="application/json" id="dbnslam-data">{to_json(data)}</script>\n'
        f"<script>{code}</script>\n</body>\n</html>\n"
    )


def read_page_data(path) -> dict:
    """The JSON block of a page this module wrote (what the page's scripts draw from)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise PageError(f"{path}: cannot read the page ({type(exc).__name__}: {exc})") from None
    match = _DATA.search(text)
    if match is None:
        raise PageError(f"{path}: no dbnslam data block (not a page dbnslam wrote)")
    try:
        return json.loads(match.group(1).replace("<\\/", "</"))  # (older pages escaped "</")
    except ValueError as exc:
        raise PageError(f"{path}: its dbnslam data block is damaged ({exc})") from None


_STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.2em; color: #222; }
h1 { font-size: 1.3em; } h2 { font-size: 1.1em; margin-top: 1.4em; }
table { border-collapse: collapse; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 2px 6px; text-align: right; }
th { background: #f2f2f2; cursor: pointer; user-select: none; }
td:first-child, th:first-child { text-align: left; }
.controls { margin: 0.6em 0; display: flex; gap: 0.6em; align-items: center; flex-wrap: wrap; }
.note { color: #555; font-size: 0.85em; }
"""
