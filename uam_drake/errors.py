"""Errors shared across the package (kept free of imports so that any
configuration module can raise them)."""


class ScenarioError(ValueError):
    """A scenario file has an unknown key or a bad value."""
