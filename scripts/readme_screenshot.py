"""README picture: the dashboard of a real ``flexarm serve`` mid-run, in headless Chromium.

    python scripts/readme_screenshot.py docs/dashboard.png
    python scripts/readme_screenshot.py docs/dashboard.png --sequence docs/run-sequence


Starts the server on free loopback ports, runs the payload-change scenario in real
time (omega0 identified at ~0.2 s, the tip mass doubled at 2.2 s and re-identified by
~2.6 s, the third move from 3.0 to 4.0 s) and takes the picture once the browser
shows t >= 3.1 s, with the arm on its way back. ``--sequence DIR`` also writes an image
sequence of the same run (``DIR/01-t0.35s.png`` ...: before the first identification, the first
retune, the payload change, its re-identification) and ``DIR/README.md`` listing the frames
with the run time each one shows.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root: tests/ and web/

from tests.server.serverproc import ServerProcess, free_port
from web.browser import chromium_context
from web.safety import ESTOP_LABEL
from web.screenshot import CONNECTED_JS, shrink_png


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path)
    ap.add_argument("--at", type=float, default=3.1, help="run time of the picture, s")
    ap.add_argument("--sequence", type=Path, help="also write an image sequence of the run into this directory")
    args = ap.parse_args()
    frames: list[tuple[float, bytes]] = []
    dport = free_port()
    server = ServerProcess(Path(tempfile.mkdtemp(prefix="flexarm-shot-")), FLEXARM_DASHBOARD_PORT=str(dport))
    try:
        with chromium_context(width=1600, height=900) as context:
            page = context.new_page()
            page.goto(server.browser_url(dport))
            page.wait_for_function(CONNECTED_JS, timeout=60_000)
            page.get_by_role("button", name=ESTOP_LABEL, exact=True).wait_for(timeout=60_000)
            # payload-change with 40 moves: the picture (taken seconds after it is asked for, on a
            # software-rendering browser) catches the arm moving two times in three
            params = {"trajectory": {"moves": 40}}
            started = server.client.post(
                "/api/run/start", json={"scenario": "payload-change", "params": params, "duration_s": 60.0}
            )
            started.raise_for_status()
            page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")
            for at in (SEQUENCE_AT if args.sequence else ()):
                frames.append(_shot(page, at))
            png = _shot(page, args.at)[1]
    finally:
        server.close()
    args.out.write_bytes(png)
    print(f"wrote {args.out} ({len(png) / 1000:.0f} kB)")
    if args.sequence:
        args.sequence.mkdir(parents=True, exist_ok=True)
        lines = ["# The dashboard through one payload-change run", "",
                 "Frames of one real `flexarm serve` run in headless Chromium, taken by",
                 "`python scripts/readme_screenshot.py docs/dashboard.png --sequence docs/run-sequence`.", ""]
        for i, (t, frame) in enumerate(frames, 1):
            name = f"{i:02d}-t{t:.2f}s.png"
            (args.sequence / name).write_bytes(frame)
            lines.append(f"{i}. t = {t:.2f} s: {SEQUENCE_WHAT[i - 1]} ![]({name})")
        (args.sequence / "README.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
        print(f"wrote {len(frames)} frames into {args.sequence}")
    return 0


#: run times of the sequence's frames (s) and what each shows (payload-change: omega0 identified
#: at ~0.2 s, the tip mass doubled at 2.2 s, re-identified by ~2.6 s)
SEQUENCE_AT = (0.1, 0.6, 2.3, 2.8)
SEQUENCE_WHAT = ("the first move, before the first identification",
                 "omega0 identified and the controller retuned",
                 "just after the tip mass doubled",
                 "re-identified and retuned for the heavier tip")
T_SHOWN_JS = "() => { const m = document.body.innerText.match(/t = (\\d+\\.\\d\\d) s/); return m ? +m[1] : null; }"


def _shot(page: Any, at: float) -> tuple[float, bytes]:
    """(the run time the page shows, its PNG) once the page shows t >= ``at``."""
    page.wait_for_function(f"() => (({T_SHOWN_JS})() ?? -1) >= {at}", timeout=90_000)
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    shown = page.evaluate(T_SHOWN_JS)
    return float(shown if shown is not None else at), shrink_png(page.screenshot(type="png"))


if __name__ == "__main__":
    sys.exit(main())
