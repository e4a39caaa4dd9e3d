"""Text that comes from data, made safe for the page: shown as text, never run as markup.

Track ids, scene and recording names, agent kinds, file names, the contents of a ``--results``
folder and error messages that quote any of them all come from files someone else may have
written. viser renders markdown with raw HTML enabled (its ``rehypeRawDom``: "markdown must
come from a trusted server") and ``add_html`` as ``innerHTML``, so one id such as
``<img src=x onerror=...>`` in a CSV would run script in the dashboard's page, where the access
token lives. Three layers keep that from happening:

- every data-derived string is escaped where it is interpolated: :func:`md` inside markdown
  (every ASCII punctuation character backslash-escaped, ``<`` ``>`` ``&`` as entities, so no tag,
  link, image, code span, table cell break or emphasis can form), :func:`html` inside the
  dashboard's own HTML snippets;
- every markdown string the dashboard sends goes through :func:`markdown` last, which turns any
  ``<`` left into ``&lt;``: the dashboard's own markdown never uses raw HTML, so a missed
  interpolation still cannot make a tag (``tests/test_app_textsafe.py`` checks, on the source,
  that every ``add_markdown`` and markdown ``.content`` goes through it);
- markdown read from a file (``table.md`` of a results folder) goes through
  :func:`untrusted_markdown`: tables and emphasis kept, HTML, links, images, autolinks and code
  neutralised.

GFM also links bare ``www.x``, ``http://x`` and ``a@b.c`` in plain text, escaped or not (checked
in Chromium): both escapes put an invisible WORD JOINER (U+2060) into those patterns.

Control characters and bidirectional overrides are shown, not obeyed (:func:`visible`): a C0
control as its Unicode control picture (``\\n`` -> ``\u240a``), the others as U+FFFD, so a name
cannot break a line, a table row or the reading order.
"""

from __future__ import annotations

import html as _html
import re

#: C0 controls, DEL and C1 controls.
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")
#: Bidirectional embeddings, overrides and isolates ("Trojan Source"), and the line/paragraph
#: separators, which a renderer may obey.
_BIDI = re.compile(r"[\u202a-\u202e\u2066-\u2069\u2028\u2029\u200e\u200f\u061c]")
#: ASCII punctuation: everything CommonMark lets a backslash escape.
_PUNCT = re.compile(r"""([!"#$%'()*+,\-./:;=?@\[\\\]^_`{|}~])""")
_ENTITIES = {"<": "&lt;", ">": "&gt;", "&": "&amp;"}
#: What :func:`untrusted_markdown` escapes: everything but the table and emphasis syntax
#: (``|`` ``-`` for tables, ``*`` ``_`` for emphasis, ``#`` for headings, ``%`` ``+`` ``(`` ``)``
#: ``,`` for words), i.e. all that makes links, images, code and autolinks (``:`` ``/`` ``.``
#: ``@`` included: ``http://``, ``www.`` and ``a@b.c`` link themselves in GFM).
_UNTRUSTED = re.compile(r"""([!"$'./:;=?@\[\\\]^`{}~])""")


#: What GFM turns into a link by itself, in plain text, escapes or not (remark-gfm links text
#: nodes after escapes are resolved): ``www.``, a scheme's ``:``, an e-mail's ``@``. A WORD
#: JOINER (U+2060, invisible) after ``www`` / the scheme and before ``@`` breaks the pattern.
_AUTOLINK = re.compile(r"(?i)(\bwww(?=\.)|\b(?:https?|ftp|mailto|xmpp)(?=:))|(?=@)")


def _unlink(text: str) -> str:
    return _AUTOLINK.sub(lambda m: (m.group(1) or "") + "\u2060", text)


def _picture(m: re.Match) -> str:
    c = ord(m.group(0))
    if c < 0x20:
        return chr(0x2400 + c)
    return "\u2421" if c == 0x7F else "\ufffd"


def visible(text: object) -> str:
    """``str(text)`` with control characters and bidi overrides replaced by visible marks."""
    return _BIDI.sub("\ufffd", _CONTROL.sub(_picture, str(text)))


def md(text: object) -> str:
    """``text`` as literal text inside markdown (a table cell, bold, a sentence).

    Examples: ``"P1" -> "P1"``, ``"ego*" -> "ego\\*"``, ``"<b>" -> "&lt;b&gt;"``,
    ``"a|b" -> "a\\|b"``.
    """
    out = _PUNCT.sub(r"\\\1", _unlink(visible(text)))
    return "".join(_ENTITIES.get(ch, ch) for ch in out)


def html(text: object) -> str:
    """``text`` as literal text inside HTML (element content or a quoted attribute)."""
    return _html.escape(visible(text), quote=True)


def markdown(text: str) -> str:
    """The last pass over markdown the dashboard sends: no raw HTML can remain (``<`` becomes
    ``&lt;``, which renders as ``<``; the dashboard's own markdown never holds a tag)."""
    return text.replace("<", "&lt;")


def untrusted_markdown(text: str) -> str:
    """Markdown from a file (``table.md``): line structure, pipe tables, headings and emphasis
    kept; raw HTML, links, images, autolinks, code spans and control characters neutralised."""
    lines = []
    for line in str(text).splitlines():
        line = _UNTRUSTED.sub(r"\\\1", _unlink(visible(line)))
        lines.append("".join(_ENTITIES.get(ch, ch) for ch in line))
    return "\n".join(lines)


def add_markdown(gui, text: str, **kwargs):
    """``gui.add_markdown`` of ``text`` after :func:`markdown` (the only way the dashboard adds
    markdown; ``tests/test_app_textsafe.py`` checks the source for others)."""
    return gui.add_markdown(markdown(text), **kwargs)


def set_markdown(handle, text: str) -> None:
    """Set a markdown handle's content after :func:`markdown`, unless it already shows it."""
    text = markdown(text)
    if handle.content != text:
        handle.content = text


def add_html(gui, text: str, **kwargs):
    """``gui.add_html`` of dashboard-built HTML (every data string in it through :func:`html`)."""
    return gui.add_html(text, **kwargs)


def set_html(handle, text: str) -> None:
    """Set an HTML handle's content (built by the dashboard, every data string through
    :func:`html`), unless it already shows it."""
    if handle.content != text:
        handle.content = text
