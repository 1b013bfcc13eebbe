"""The text helpers every name passes through on its way to a terminal, report.md, a figure or a
page: nothing in a name can execute, reorder the text around it, or end the block it is in."""

from __future__ import annotations

import unicodedata

import matplotlib.pyplot as plt
from hypothesis import given
from hypothesis import strategies as st
from markdown_it import MarkdownIt

from dbnslam.text import fenced, figure_label, markdown_text, printable

#: what a terminal or a browser acts on, or uses to reorder or hide text (Unicode's categories)
_ACTED_ON = {"Cc", "Cf", "Zl", "Zp", "Cs"}


_ACTING = st.characters(categories=["Cc", "Cf", "Zl", "Zp", "Cs"])


@given(st.text(st.one_of(st.characters(), _ACTING)))
def test_printable_leaves_nothing_a_terminal_or_a_browser_acts_on(text):
    out = printable(text)
    out.encode("utf-8")  # no lone surrogate left either
    kept = {"\n", "\t", "\u200c", "\u200d"}  # joiners (emoji, Persian script)
    hidden = [ch for ch in out if unicodedata.category(ch) in _ACTED_ON and ch not in kept]
    assert not hidden, hidden
    # and whatever was printable stays as typed
    if text.isprintable():
        assert out == text


def test_printable_names_each_escaped_character():
    assert printable("a\x1b[31mred") == "a\\x1b[31mred"  # ANSI colour: shown, not applied
    assert printable("csi\x9b2J") == "csi\\x9b2J"  # the one-byte C1 CSI clears a VT terminal
    assert printable("\u202eevil") == "\\u202eevil"  # Trojan Source's right-to-left override
    assert printable("line\u2028sep") == "line\\u2028sep"
    assert printable("two\nlines\ttab") == "two\nlines\ttab"


def test_markdown_text_is_one_line_of_entities():
    assert markdown_text("<b>x</b> & y\nz") == "&lt;b&gt;x&lt;/b&gt; &amp; y z"


@given(st.text(alphabet=st.sampled_from("`~ ab\n"), max_size=40))
def test_no_content_closes_its_fence(content):
    # rendered by a CommonMark parser, the block holds exactly the content: nothing closed it
    tokens = MarkdownIt("commonmark").parse("\n".join(fenced(content)) + "\n\nafter\n")
    blocks = [t for t in tokens if t.type == "fence"]
    assert len(blocks) == 1
    assert blocks[0].content == content + "\n" or (content == "" and blocks[0].content == "")


def test_figure_label_is_one_short_line_that_mathtext_leaves_alone():
    name = "$\\frac{1}{0}$ a\nb"  # as it is, mathtext: a fraction (or a parse error)
    fig, ax = plt.subplots()
    ax.set_title(figure_label(name, width=32))
    fig.canvas.draw()
    # what Matplotlib draws: the name's characters on one line, no mathtext
    assert ax.title._preprocess_math(ax.title.get_text()) == ("$\\frac{1}{0}$ a b", False)
    plt.close(fig)
    assert figure_label("x" * 50, width=32) == "x" * 31 + "\u2026"
