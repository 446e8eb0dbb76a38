"""Crash-safe run records on disk."""
