"""Sub-commands of the ``flexarm`` CLI, one module each.

Each module defines ``register(subparsers)`` that adds its parser and sets
``func`` to a callable taking the parsed namespace and returning an exit code.
"""
