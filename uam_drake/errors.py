"""Errors shared across the package (kept free of imports so that any
configuration module can raise them)."""


class ScenarioError(ValueError):
    """A scenario file has an unknown key or a bad value."""


class UsageError(ValueError):
    """A command-line request that cannot be carried out as given (a bad
    flag combination, an output folder that cannot be made, a missing
    optional dependency); the CLI prints it on one line and exits 2."""


def Require(condition, key: str, message: str):
    """Raises ScenarioError ``'key': message`` unless ``condition``: the one
    check every layer's configuration validation is written with."""
    if not condition:
        raise ScenarioError(f"'{key}': {message}")
