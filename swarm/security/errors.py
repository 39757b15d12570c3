"""The errors of :mod:`swarm.security`, apart so that its modules share them without cycles."""

from __future__ import annotations

from swarm.errors import InputError

__all__ = ["KeysError"]


class KeysError(InputError):
    """Bad key material, a bad roster, or a key folder that cannot be written."""
