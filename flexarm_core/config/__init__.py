"""A run's configuration.

Every parameter with its unit and range, overrides, the check of a whole configuration, and the named
scenarios.
"""
