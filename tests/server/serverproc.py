"""`flexarm serve` as a real child process on 127.0.0.1 (for signals, memory and load)."""

from __future__ import annotations

import os
import secrets
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import httpx

from tests.server.conftest import wait_for


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


def rss_kib(pid: int) -> int:
    """Resident set size of ``pid`` in KiB, from /proc/<pid>/status (VmRSS)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise ValueError(f"no VmRSS for pid {pid}")


def gone(pid: int) -> bool:
    """True once ``pid`` has exited (absent, or a zombie nobody has reaped yet)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


class ServerProcess:
    """``python -m server.cli serve`` in its own session (so a test can signal the whole group)."""

    def __init__(self, data_dir: Path, **env: str) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.ws_url = f"ws://127.0.0.1:{self.port}"
        # the secret of the printed URLs, known here so a browser can open the dashboard
        self.browser_token = env.get("FLEXARM_BROWSER_TOKEN") or secrets.token_urlsafe(24)
        full_env = {**os.environ, "FLEXARM_DASHBOARD_PORT": "0", "FLEXARM_BROWSER_TOKEN": self.browser_token, **env}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "server.cli", "serve", "--port", str(self.port), "--data-dir", str(data_dir)],
            env=full_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
        )
        self.client = httpx.Client(base_url=self.url, timeout=10)

        def healthy() -> dict[str, Any] | None:
            try:
                health: dict[str, Any] = self.client.get("/api/health").json()
                return health if health["loop_alive"] else None
            except httpx.TransportError:
                assert self.proc.poll() is None, "the server exited while starting"
                return None

        health = wait_for(healthy, timeout_s=90, what="the server to start")
        self.pid = self.proc.pid
        self.loop_pid: int = health["loop_pid"]

    def browser_url(self, port: int | None = None) -> str:
        """The URL a browser opens (API or, with ``port``, the dashboard): it starts the session."""
        return f"http://127.0.0.1:{port or self.port}/?token={self.browser_token}"

    def close(self) -> str:
        """Kill what is left; return the server's output."""
        self.client.close()
        if self.proc.poll() is None:
            self.proc.kill()
        out, _ = self.proc.communicate(timeout=30)
        if not gone(self.loop_pid):
            os.kill(self.loop_pid, 9)
        return out
