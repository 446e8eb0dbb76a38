"""README picture: the dashboard of a real ``flexarm serve`` mid-run, in headless Chromium.

    python scripts/readme_screenshot.py docs/dashboard.png

Starts the server on free loopback ports, runs the payload-change scenario in real
time (omega0 identified at ~0.2 s, the tip mass doubled at 2.2 s and re-identified by
~2.6 s, the third move from 3.0 to 4.0 s) and takes the picture once the browser
shows t >= 3.1 s, with the arm on its way back.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repo root: tests/ and web/

from tests.server.serverproc import ServerProcess, free_port
from web.browser import chromium_context
from web.safety import ESTOP_LABEL
from web.screenshot import CONNECTED_JS, shrink_png


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path)
    ap.add_argument("--at", type=float, default=3.1, help="run time of the picture, s")
    args = ap.parse_args()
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
            page.wait_for_function(
                f"() => {{ const m = document.body.innerText.match(/t = (\\d+\\.\\d\\d) s/); "
                f"return m && +m[1] >= {args.at}; }}",
                timeout=90_000,
            )
            page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")
            page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
            png = shrink_png(page.screenshot(type="png"))
    finally:
        server.close()
    args.out.write_bytes(png)
    print(f"wrote {args.out} ({len(png) / 1000:.0f} kB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
