"""A run.

A configuration checked whole (overrides, feasibility), the adaptive controller that composes the
blocks, the session that steps it against a backend, the lifecycle, what it records and logs, its
summary and the known-omega0 shadow, and offline simulation.
"""
