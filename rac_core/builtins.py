"""Implementations shipped with rac-core, registered through the same hooks as any plugin."""
