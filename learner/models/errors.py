"""The one exception type a bad ``model:`` block raises.

It lives in its own module so that builders (``learner.models.dpnet`` and friends) can raise it
without importing the package ``__init__`` (which imports them lazily).
"""
from __future__ import annotations


class ModelConfigError(ValueError):
    """A ``model:`` block names an unknown architecture, key or value.

    The message starts with the key path (``model.gating: expected 'full' or 'light', got 'x'``) so a
    user can find the offending line of the YAML file.
    """

    @property
    def key_path(self) -> str:
        """The key path the message starts with (``model.gating``)."""
        return str(self).partition(": ")[0]

    @property
    def problem(self) -> str:
        """The message after the key path."""
        return str(self).partition(": ")[2]
