"""Operating the daemon: service unit, logging setup, the operator CLI commands."""
