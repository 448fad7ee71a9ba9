"""controller_host package."""
