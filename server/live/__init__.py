"""The live Foxglove view of a run: ``flexarm serve --foxglove-port N`` (docs/records.md, "Live view").

:func:`start_foxglove_if_enabled` is the composition root's one hook (the API's lifespan):
a :class:`~server.live.bridge.FoxgloveBridge` on the API's host, fed by a
:class:`~server.live.sampler.LabSampler` at the stream's rate, under the API's access policy.
"""

from __future__ import annotations

import logging

from server.api.origin import AccessPolicy
from server.lab import LabService
from server.live.bridge import FoxgloveBridge
from server.live.sampler import LabSampler, live_channels
from server.settings import Settings

log = logging.getLogger(__name__)


def start_foxglove_if_enabled(lab: LabService, settings: Settings, *, policy: AccessPolicy) -> FoxgloveBridge | None:
    """The bridge, listening, if ``settings.foxglove_port`` is set; None if off or it cannot bind (logged)."""
    if not settings.foxglove_port:
        return None
    sampler = LabSampler(lab)
    bridge = FoxgloveBridge(sampler.poll, channels=live_channels(), host=settings.host,
                            port=settings.foxglove_port, policy=policy, rate_hz=settings.stream_rate_hz,
                            metadata={"backend": settings.backend, "sample_time_s": repr(settings.sample_time_s)},
                            max_per_address=settings.stream_max_per_credential, max_clients=settings.stream_max_total,
                            max_total_rate_hz=settings.stream_max_total_rate_hz)
    try:
        bridge.start()
    except OSError as exc:
        log.error("Foxglove bridge not started on %s:%s: %s", settings.host, settings.foxglove_port, exc)
        return None
    return bridge


def stop_foxglove(bridge: FoxgloveBridge | None) -> None:
    if bridge is not None:
        bridge.stop()
