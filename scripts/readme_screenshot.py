"""README picture: the dashboard of a real ``flexarm serve`` mid-run, in headless Chromium.

    python scripts/readme_screenshot.py docs/dashboard.png
    python scripts/readme_screenshot.py docs/dashboard.png --sequence docs/run-sequence


Starts the server on free loopback ports, runs the payload-change scenario in real
time with 40 moves (omega0 identified on the first move at ~0.3 s, the tip mass doubled at
3.7 s, near the end of the third move, and re-identified by ~4.0 s; at PAYLOAD_CHANGE_S with
``--sequence``) and takes the picture
once the browser shows t >= ``--at`` (after the sequence's frames, with ``--sequence``).
``--sequence DIR`` also writes an image sequence of a run whose payload changes at 12 s
(``DIR/01-t1.34s.png`` ..., asked for at 0.1, 4, 12.5 and 17 s: after the first
identification, before and after the change) and ``DIR/README.md`` captioning each frame
with what the page's status line said around it.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root: tests/ and web/

from tests.server.serverproc import ServerProcess, free_port
from web.browser import chromium_context, wait_until_drawing
from web.safety import ESTOP_LABEL
from web.screenshot import CONNECTED_JS, shrink_png


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path)
    ap.add_argument("--at", type=float, default=5.4, help="run time of the picture, s (in the move after the change)")
    ap.add_argument("--sequence", type=Path, help="also write an image sequence of the run into this directory")
    args = ap.parse_args()
    frames: list[tuple[float, str, bytes]] = []
    dport = free_port()
    server = ServerProcess(Path(tempfile.mkdtemp(prefix="flexarm-shot-")), FLEXARM_DASHBOARD_PORT=str(dport))
    try:
        with chromium_context(width=1600, height=900) as context:
            page = context.new_page()
            page.goto(server.browser_url(dport))
            page.wait_for_function(CONNECTED_JS, timeout=60_000)
            page.get_by_role("button", name=ESTOP_LABEL, exact=True).wait_for(timeout=60_000)
            wait_until_drawing(page)  # the picture shows the run, not a page still compiling shaders
            # payload-change with 40 moves: the picture (taken seconds after it is asked for, on a
            # software-rendering browser) catches the arm moving two times in three
            # with --sequence the payload changes at PAYLOAD_CHANGE_S instead of 3.7 s, so that the
            # frames (seconds apart on this browser) fall before and after it
            params: dict[str, Any] = {"trajectory": {"moves": 40}}
            if args.sequence:
                params["payload"] = {"change_time": PAYLOAD_CHANGE_S}
            started = server.client.post(
                "/api/run/start", json={"scenario": "payload-change", "params": params, "duration_s": 60.0}
            )
            started.raise_for_status()
            page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")
            for at in (SEQUENCE_AT if args.sequence else ()):
                frames.append(_shot(page, at))
            png = _shot(page, args.at)[2]
    finally:
        server.close()
    args.out.write_bytes(png)
    print(f"wrote {args.out} ({len(png) / 1000:.0f} kB)")
    if args.sequence:
        args.sequence.mkdir(parents=True, exist_ok=True)
        lines = ["# The dashboard through one payload-change run", "",
                 "Frames of one real `flexarm serve` run in headless Chromium, taken by",
                 "`python scripts/readme_screenshot.py docs/dashboard.png --sequence docs/run-sequence`.", ""]
        for old in args.sequence.glob("*.png"):  # the frames of an earlier run
            old.unlink()
        for i, (t, caption, frame) in enumerate(frames, 1):
            name = f"{i:02d}-t{t:.2f}s.png"
            (args.sequence / name).write_bytes(frame)
            lines.append(f"{i}. {caption} ![]({name})")
        (args.sequence / "README.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
        print(f"wrote {len(frames)} frames into {args.sequence}")
    return 0


#: run times the sequence's frames are asked for (s): payload-change identifies omega0 at ~0.2 s;
#: for the sequence the tip mass doubles at PAYLOAD_CHANGE_S and is re-identified ~0.4 s later. A
#: software-rendering browser draws a running dashboard at ~5 frames/s and a picture takes it
#: seconds, so a frame shows a later time than asked: each caption is what the page's own status
#: line said just before and just after it.
PAYLOAD_CHANGE_S = 12.0
SEQUENCE_AT = (0.1, 4.0, PAYLOAD_CHANGE_S + 0.5, PAYLOAD_CHANGE_S + 5.0)
T_SHOWN_JS = "() => { const m = document.body.innerText.match(/t = (\\d+\\.\\d\\d) s/); return m ? +m[1] : null; }"
STATUS_JS = """() => {
  const text = document.body.innerText;
  const pick = (re) => { const m = text.match(re); return m ? m[1] : null; };
  return {t: pick(/t = (\\d+\\.\\d\\d) s/), estimator: pick(/estimator: (\\w+)/),
          omega0: pick(/in use (\\d+\\.?\\d*) rad\\/s/)};
}"""


def _shot(page: Any, at: float) -> tuple[float, str, bytes]:
    """(the run time the page showed just before, a caption of its status, its PNG) once the page shows t >= ``at``."""
    page.wait_for_function(f"() => (({T_SHOWN_JS})() ?? -1) >= {at}", timeout=90_000)
    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
    before = page.evaluate(STATUS_JS)
    png = shrink_png(page.screenshot(type="png"))
    after = page.evaluate(STATUS_JS)
    caption = (f"the status line read t = {before['t']} s just before the picture and t = {after['t']} s,"
               f" estimator {after['estimator']}, omega0 in use {after['omega0']} rad/s just after")
    return float(before["t"] if before["t"] is not None else at), caption, png


if __name__ == "__main__":
    sys.exit(main())
