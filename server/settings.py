"""Server settings: command-line options and ``FLEXARM_*`` environment variables, typed."""

from __future__ import annotations

import ipaddress
import re
from pathlib import Path
from typing import Annotated, Any, Literal

import platformdirs
from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

#: Shortest operator token accepted: 16 characters of ``secrets.token_urlsafe`` carry ~96 bits,
#: far beyond guessing over HTTP; a shorter one is more likely a typo or a placeholder.
MIN_TOKEN_CHARS = 16
_ORIGIN = re.compile(r"https?://[^/\s?#@]+/?", re.IGNORECASE)


def default_data_dir() -> Path:
    """Where runs are kept unless told otherwise: the platform's user data dir for flexarm."""
    return Path(platformdirs.user_data_dir("flexarm", appauthor=False))


class Settings(BaseSettings):
    """Everything ``flexarm serve`` can be told; each field also reads ``FLEXARM_<NAME>``.

    Binding to anything but loopback needs ``operator_token`` (checked here, so no way of
    building the settings skips it)."""

    model_config = SettingsConfigDict(env_prefix="FLEXARM_", extra="ignore")

    host: str = Field(default="127.0.0.1", description="address the API binds to")
    port: int = Field(default=8000, ge=0, le=65535, description="API port")
    dashboard_port: int = Field(default=8080, ge=0, le=65535, description="viser dashboard port; 0 = no dashboard")
    foxglove_port: int = Field(
        default=0, ge=0, le=65535,
        description="live Foxglove WebSocket (foxglove.websocket.v1) port on the API's host; 0 = off")
    data_dir: Path = Field(default_factory=default_data_dir, description="where run records are kept")
    backend: Literal["sim", "udp"] = Field(default="sim", description="sim = embedded simulated arm, udp = rig bridge")
    rig_address: str = Field(default="127.0.0.1:9870", description="host:port of the rig (backend udp)")
    rig_sync_timeout_s: float = Field(default=1.0, gt=0, le=30, description="wait for the rig's first frame, s")
    rig_read_timeout_s: float = Field(
        default=5e-4, ge=0, le=5e-3, description="wait this long for a late rig frame within a period, s")
    sample_time_s: float = Field(default=2e-3, ge=5e-4, le=1e-2, description="default control period Ts, s")
    spin_s: float = Field(
        default=1e-3, ge=0, le=5e-3, description="spin this long before each deadline (at most half the period), s"
    )
    rt_priority: int = Field(default=50, ge=0, le=99, description="SCHED_FIFO priority of the loop; 0 = normal")
    loop_cpu: int | None = Field(default=None, ge=0, description="pin the loop process to this CPU")
    watchdog_periods: int = Field(default=5, ge=1, le=1000, description="bad periods before the loop faults")
    experiment_workers: int = Field(
        default=1, ge=1, le=64,
        description="jobs (experiments and sweeps) that run at once, each in its own process; the rest wait in order",
    )
    job_max_samples: int = Field(
        default=25_000_000, ge=1,
        description="work budget of one job (POST /api/experiments, /api/sweeps): samples summed over its runs")
    job_max_disk_bytes: int = Field(
        default=1 << 30, ge=0, description="disk budget of one experiments job: bytes its run records take")
    job_max_live: int = Field(
        default=32, ge=1, le=10_000, description="jobs that may be queued or running at once; past that, a 429")
    stream_rate_hz: float = Field(default=50.0, gt=0, le=500, description="default WS /api/stream rate, Hz")
    # Telemetry caps (WS /api/stream, the dashboard's viser clients, the Foxglove bridge; each
    # counts its own). The defaults admit a class of 30 seats with a viewer each at the default
    # 50 Hz (1,500 msg/s) with room to spare; a client over a cap is refused at once, with the cap
    # named, never accepted and starved.
    stream_max_per_credential: int = Field(
        default=8, ge=1, le=10_000,
        description="telemetry streams one credential may hold open at once (a valid token is one "
                    "credential; token-less readers count as one per client address)")
    stream_max_total: int = Field(default=64, ge=1, le=10_000,
                                  description="telemetry streams open at once, all credentials together")
    stream_max_total_rate_hz: float = Field(
        default=10_000.0, ge=1, le=1_000_000,
        description="messages per second all telemetry streams together may ask for (the sum of their "
                    "rates); a stream that would exceed it is refused")
    seats: int = Field(default=0, ge=0, le=64,
                       description="sandbox seats of a class beside the ordinary arm (simulated arms); 0 = none")
    class_seed: int = Field(default=0, ge=0, le=2**32 - 1,
                            description="seed of the seats' hidden tip masses: the same seed re-creates the class")
    # The class's rig (server.seats.rig_desk): its slots, the grace a dropped seat keeps its place for,
    # and each seat's cap of rig time; the ranges are the queue's (server.seats.rig_queue)
    rig_slot_s: float | None = Field(
        default=None, ge=3, le=3600,
        description="a class's rig shared by a queue: each seat's slot on it, s (3-3600; needs --seats and the "
                    "UDP bridge); default: no queue")
    rig_grace_s: float = Field(default=30.0, ge=2, le=600,
                               description="a seat whose page goes away keeps its place this long, s (2-600)")
    rig_cap_s: float = Field(default=0.0, ge=0, le=36000,
                             description="each seat's rig time over the class, s (0-36000; 0 = no cap)")
    rig_omega0: float | None = Field(
        default=None, gt=0, le=1000,
        description="the rig's reference omega0 the lab's rig question is graded against, rad/s (0-1000]: the "
                    "omega0 of the emulator's configuration, or the operator's measured value for a real rig")
    api_silence_s: float = Field(
        default=1.0, ge=0, le=60,
        description="a realtime run faults (0 V) when the API's event loop has not beaten for this long, s: "
                    "a server too busy to answer could not pass on an e-stop either; 0 = no such rule")
    operator_token: SecretStr | None = Field(
        default=None, min_length=MIN_TOKEN_CHARS,
        description="bearer token for state-changing requests and the dashboard's controls; "
                    "required unless host is loopback (e.g. secrets.token_urlsafe())")
    browser_token: SecretStr | None = Field(
        default=None, min_length=MIN_TOKEN_CHARS,
        description="the secret in the printed URLs (/?token=...) that opens a browser session; "
                    "default: a new random one at every start")
    allowed_hosts: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        description="host names (besides localhost, IP addresses, the bind host and this machine's name) "
                    "that may appear in a request's Host header; comma-separated; '*' turns the check off "
                    "(only behind a proxy that checks Host itself)")
    allowed_origins: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        description="origins (scheme://host[:port]) besides the server's own that browsers may send requests "
                    "from; comma-separated; '*' = any (state changes from a browser still need the session)")

    @field_validator("allowed_hosts", "allowed_origins", mode="before")
    @classmethod
    def _comma_separated(cls, value: Any) -> Any:
        if isinstance(value, str):  # FLEXARM_ALLOWED_HOSTS=a.example,b.example
            return [part.strip() for part in value.split(",") if part.strip()]
        return value

    @field_validator("allowed_origins")
    @classmethod
    def _origin_shape(cls, value: list[str]) -> list[str]:
        for origin in value:
            if origin != "*" and not _ORIGIN.fullmatch(origin):
                raise ValueError(f"{origin!r} is not an origin: write scheme://host[:port], e.g. https://lab.example")
        return [o.rstrip("/").lower() for o in value]

    @model_validator(mode="before")
    @classmethod
    def _rig_through_the_bridge(cls, data: Any) -> Any:
        """A class's rig (``rig_slot_s``) is driven through the UDP bridge: the backend is udp unless told."""
        if isinstance(data, dict):
            for key, option, (low, high) in RIG_RANGES:
                _check_range(data.get(key), option, low, high)
        if isinstance(data, dict) and data.get("rig_slot_s") is not None:
            if data.get("backend", "udp") != "udp":
                raise ValueError("a class's rig (--rig-slot) is driven through the UDP bridge: leave --backend "
                                 "out or give --backend udp")
            data = {**data, "backend": "udp"}
        return data

    @model_validator(mode="after")
    def _rig_needs_seats(self) -> Settings:
        if self.rig_slot_s is not None and self.seats < 1:
            raise ValueError("--rig-slot shares the rig among a class's seats: give --seats N (1-64) too")
        if self.rig_cap_s and self.rig_slot_s is not None and self.rig_cap_s < self.rig_slot_s:
            raise ValueError(f"--rig-cap {self.rig_cap_s:g} s is shorter than one slot ({self.rig_slot_s:g} s): "
                             "give 0 (no cap) or at least the slot")
        return self

    @model_validator(mode="after")
    def _token_off_loopback(self) -> Settings:
        check_exposure(self.host, self.operator_token)
        return self


#: the rig's options and their ranges [s], checked with a message that names the option and the range
RIG_RANGES = (("rig_slot_s", "--rig-slot", (3.0, 3600.0)), ("rig_grace_s", "--rig-grace", (2.0, 600.0)),
              ("rig_cap_s", "--rig-cap", (0.0, 36000.0)))


def _check_range(value: Any, option: str, low: float, high: float) -> None:
    if value is None:
        return
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{option} must be a number of seconds from {low:g} to {high:g}, got {value!r}") from None
    if not low <= number <= high:  # NaN fails too
        raise ValueError(f"{option} must be from {low:g} to {high:g} s, got {value!r}")


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and addresses in 127.0.0.0/8 or ``::1``; False for 0.0.0.0, ::, names."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:  # a host name other than localhost: may resolve to anything
        return False


def check_exposure(host: str, operator_token: SecretStr | None) -> None:
    """Refuse a non-loopback bind without an operator token (ValueError with the fix in it)."""
    if operator_token is None and not is_loopback(host):
        raise ValueError(
            f"binding to {host!r} (not loopback) needs an operator token: pass --operator-token or "
            "set FLEXARM_OPERATOR_TOKEN (at least "
            f"{MIN_TOKEN_CHARS} characters), or bind to 127.0.0.1")
