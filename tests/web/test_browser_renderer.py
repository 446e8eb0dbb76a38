"""web.browser's renderer choice: a name it does not know is refused before any browser starts."""

from __future__ import annotations

import pytest

from web.browser import CHROMIUM_ARGS, RENDERER_ARGS, Chromium


def test_an_unknown_renderer_is_refused_with_the_allowed_names() -> None:
    launcher = Chromium(None, width=800, height=600)  # no Playwright: nothing may be launched
    with pytest.raises(ValueError, match=r"'gpu' is not one of \['llvmpipe', 'swiftshader'\]"):
        launcher.new_context(renderer="gpu")


def test_the_default_arguments_are_swiftshaders() -> None:
    assert set(RENDERER_ARGS["swiftshader"]) <= set(CHROMIUM_ARGS)
    assert not set(RENDERER_ARGS["llvmpipe"]) & set(CHROMIUM_ARGS)
