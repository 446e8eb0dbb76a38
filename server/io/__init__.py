"""I/O backends beyond the core's simulated arm: the UDP hardware bridge and its rig emulator."""
