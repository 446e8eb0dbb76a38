"""Screenshot of the dashboard mid-run, taken with the headless Chromium of the tests.

``python -m web.screenshot docs/dashboard.png`` starts the fake source and the dashboard on a
free port, clicks Start, lets the paper's first experiment run in real time to ``--at``
seconds (omega0 identified at Delta = 0.5 s, the arm still moving), holds it there and
writes the PNG.
"""

from __future__ import annotations

import argparse
import io
from pathlib import Path

from web.browser import chromium_context, wait_for
from web.dashboard import start_dashboard
from web.fake_source import FakeSource
from web.safety import ESTOP_LABEL

CONNECTED_JS = "() => !!(window.__viserTestpoints && window.__viserTestpoints.uplots && " \
    "Object.keys(window.__viserTestpoints.uplots).length >= 3)"
MAX_PNG_BYTES = 400_000


def plot_x_max_js() -> str:
    """JS returning the largest x shown in any uPlot (s of run time)."""
    return ("() => Math.max(...Object.values(window.__viserTestpoints.uplots)"
            ".map(p => { const x = p.chart.data[0]; return x.length ? x[x.length - 1] : 0; }))")


def shrink_png(data: bytes) -> bytes:
    """Re-encode with a 256-colour palette when Pillow is available and it helps."""
    try:
        from PIL import Image
    except ImportError:
        return data
    image = Image.open(io.BytesIO(data)).convert("RGB")
    out = io.BytesIO()
    image.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(out, format="PNG", optimize=True)
    return out.getvalue() if len(out.getvalue()) < len(data) else data


def take(path: Path, *, at_s: float = 0.72, width: int = 1600, height: int = 900, exaggeration: float = 5.0) -> int:
    """Write the screenshot to ``path``; returns its size in bytes."""
    source = FakeSource(pause_at=at_s)
    handle = start_dashboard(source, port=0)
    try:
        with chromium_context(width=width, height=height) as context:
            page = context.new_page()
            page.goto(f"http://127.0.0.1:{handle.port}/")
            page.wait_for_function(CONNECTED_JS, timeout=60_000)
            page.get_by_role("button", name=ESTOP_LABEL, exact=True).wait_for(timeout=60_000)
            handle.set_display(exaggeration=exaggeration)
            page.get_by_role("button", name="Start", exact=True).click()
            wait_for(lambda: source.snapshot()["t"] >= at_s - 0.005, timeout_s=30, what="the run to reach --at")
            page.wait_for_function(f"() => ({plot_x_max_js()})() >= {at_s - 0.01}", timeout=30_000)
            page.wait_for_function("() => document.body.innerText.includes('frozen')", timeout=30_000)
            # The software-WebGL warning toast covers the scene; it says nothing about the arm.
            page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")
            # Two rendered animation frames after the (long since sent) last pose.
            page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
            png = shrink_png(page.screenshot(type="png"))
    finally:
        handle.stop()
        source.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(png)
    return len(png)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="PNG file to write")
    parser.add_argument("--at", type=float, default=0.72, help="run time of the picture, s")
    args = parser.parse_args(argv)
    size = take(args.out, at_s=args.at)
    print(f"wrote {args.out} ({size / 1000:.0f} kB)")
    return 0 if size <= MAX_PNG_BYTES else 1


if __name__ == "__main__":
    raise SystemExit(main())
