"""Sub-commands of ``vhand``; each module defines ``register(subparsers)``."""
