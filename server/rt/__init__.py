"""The real-time side: the pacer, the loop process and the parent's handle on it."""
