"""Supervision of a run in progress.

Loss of control (the detector over the tip error and saturation) and whether a due move starts.
"""
