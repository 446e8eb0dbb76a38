"""flexarm's composition root: the real-time loop, I/O backends, the REST API and the CLI."""
