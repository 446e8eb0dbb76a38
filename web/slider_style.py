"""Disabled sliders keep their handle at their value (issue 11, finding 6).

viser 1.1 draws a slider with Mantine's ``Slider``, whose stylesheet hides the thumb of a
disabled slider (``.mantine-Slider-thumb[data-disabled]`` gets ``display: none``) and greys
the bar. What is left in sight is viser's filled mark at the minimum, which reads as a handle
at the left end, whatever the value. The value itself is kept (``aria-valuenow`` and the
thumb's offset are right): only the drawing is wrong, so the fix is the drawing. One style
rule, installed once per page, shows a disabled thumb again, grey (it cannot be dragged: the
slider stays disabled, Mantine ignores pointer and keys on it).
"""

from __future__ import annotations

import json

import viser

from web.page_script import run_js

STYLE_ID = "flexarm-slider-style"
#: Beats Mantine's ``.m_…:where([data-disabled])`` (one class) by specificity; the colour needs
#: ``!important`` against the inline background viser sets on every thumb.
DISABLED_THUMB_CSS = (
    ".mantine-Slider-thumb[data-disabled] { display: flex; cursor: not-allowed;"
    " background: var(--mantine-color-gray-6) !important; }"
)
SLIDER_STYLE_JS = """(() => {
  if (document.getElementById(__ID__)) return;
  const style = document.createElement('style');
  style.id = __ID__;
  style.textContent = __CSS__;
  document.head.appendChild(style);
})();""".replace("__ID__", json.dumps(STYLE_ID)).replace("__CSS__", json.dumps(DISABLED_THUMB_CSS))


def install(client: viser.ClientHandle) -> None:
    """Add the rule to ``client``'s page (frame thread; idempotent in the page)."""
    run_js(client, SLIDER_STYLE_JS)
