"""Control.

The two-stage GPI design and its discrete form, the tuning at an omega0 and the run plan built from it,
the reference trajectories, the bumpless retune and the re-planned reference.
"""
