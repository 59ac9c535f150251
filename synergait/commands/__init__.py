"""One module per ``synergait`` subcommand; each exposes ``register(subparsers)``."""
