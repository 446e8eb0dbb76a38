"""The arm and what it is measured with.

The plant (motor, gear, friction, flexible link), its compiled step, the sensors and the I/O backends.
"""
