"""Text that the toolkit writes where a user reads it: comment lines of its file formats, the
terminal, ``report.md``.  Pure Python (the command line imports it before anything heavy)."""

from __future__ import annotations

import unicodedata

__all__ = [
    "comment_text",
    "fenced",
    "figure_label",
    "markdown_text",
    "printable",
    "unescape_comment",
]


def comment_text(text: str) -> str:
    """``text`` made safe for one ``# key: value`` comment line: line breaks and other control
    characters become ``\\n``-style escapes (``unescape_comment`` reverses them), so a name can
    never add a header line of its own (``# sensor: ...``)."""
    out = []
    for ch in str(text):
        if ch == "\\":
            out.append("\\\\")
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\r":
            out.append("\\r")
        elif ord(ch) < 32 or ord(ch) == 127:
            out.append(f"\\x{ord(ch):02x}")
        else:
            out.append(ch)
    return "".join(out)


#: Unicode's categories of characters that act instead of being seen: controls (Cc), formats
#: (Cf: bidirectional overrides and isolates, "Trojan Source"; zero-width spaces; the byte-order
#: mark), line and paragraph separators, and lone surrogates (which no file can encode).
_ACTING = frozenset({"Cc", "Cf", "Zl", "Zp", "Cs"})
#: ... but for these: line breaks and tabs, and the joiners of emoji and of Persian script
_KEPT = frozenset("\n\t\u200c\u200d")


def _escape(ch: str) -> str:
    code = ord(ch)
    return (
        f"\\x{code:02x}" if code < 256 else f"\\u{code:04x}" if code < 65536 else f"\\U{code:08x}"
    )


def printable(text: str) -> str:
    """``text`` for a terminal, a Markdown file, a figure or a page, shown as it is: control
    characters other than line breaks and tabs (C0, DEL and C1: terminal escape sequences among
    them) as ``\\xNN``, never executed; bidirectional overrides, zero-width and other format
    characters, separators and lone surrogates as ``\\uNNNN``, so that a name can neither
    reorder nor hide the text around it."""
    text = str(text)
    if text.isprintable():  # none of those (all are Unicode's "Other" or separators)
        return text
    return "".join(
        _escape(ch) if ch not in _KEPT and unicodedata.category(ch) in _ACTING else ch
        for ch in text
    )


def unescape_comment(text: str) -> str:
    """The inverse of :func:`comment_text`."""
    out, i = [], 0
    while i < len(text):
        ch = text[i]
        if ch == "\\" and i + 1 < len(text):
            nxt = text[i + 1]
            if nxt in "\\nr":
                out.append({"\\": "\\", "n": "\n", "r": "\r"}[nxt])
                i += 2
                continue
            code = text[i + 2 : i + 4]
            if nxt == "x" and len(code) == 2 and all(c in "0123456789abcdef" for c in code):
                out.append(chr(int(code, 16)))
                i += 4
                continue
        out.append(ch)
        i += 1
    return "".join(out)


def markdown_text(text: str) -> str:
    """``text`` (a name, a note, a reason) for a Markdown file: no raw HTML reaches a renderer
    (``&``, ``<`` and ``>`` as HTML entities, shown as typed), control characters as ``\\xNN``
    (:func:`printable`), line breaks as spaces."""
    flat = printable(str(text)).replace("\n", " ").replace("\t", " ")
    return flat.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def fenced(content: str, info: str = "") -> list[str]:
    """``content`` as the lines of a fenced code block whose fence is longer than any run of
    backticks inside it (CommonMark), so that no name in it can close the block."""
    longest, run = 0, 0
    for ch in content:
        run = run + 1 if ch == "`" else 0
        longest = max(longest, run)
    fence = "`" * max(3, longest + 1)
    return [fence + info, printable(content), fence]


def figure_label(text: str, width: int = 32) -> str:
    """``text`` (a name) for a Matplotlib label or title: one line (:func:`printable`, breaks
    as spaces), ``$`` escaped so that no name is parsed as mathtext, cut to ``width``
    characters with an ellipsis (the page and the tables show it whole)."""
    flat = printable(str(text)).replace("\n", " ").replace("\t", " ")
    if len(flat) > width:
        flat = flat[: width - 1] + "\u2026"
    return flat.replace("$", r"\$")
