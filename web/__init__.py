"""flexarm's viser dashboard: the rig in 3D, the paper's plots live, operator controls.

The server implements :class:`DashboardSource` and calls :func:`start_dashboard`;
:class:`~web.fake_source.FakeSource` stands in for it in tests and development.
"""

from web.dashboard import DashboardHandle, start_dashboard
from web.source import TELEMETRY_COLUMNS, Command, DashboardSource, Snapshot

__all__ = ["TELEMETRY_COLUMNS", "Command", "DashboardHandle", "DashboardSource", "Snapshot", "start_dashboard"]
