"""Errors of the polynomial-chaos layer (:mod:`swarm.pce`).

::

    SwarmError                       base of every error the library raises on purpose
    ├── InputError                   bad input from a user (priors, sample arrays, orders)
    └── PCEError                     an ensemble or expansion step failed
        └── DatabaseError            a coefficient database that cannot be trusted: not
                                     HDF5, wrong schema version, missing dataset, hash
                                     mismatch, corrupted or incomplete chunks

Bad arguments (a negative standard deviation, fewer ensemble members than
polynomial terms, mismatched shapes) raise :class:`swarm.errors.InputError`;
the classes here report failures of the work itself.
"""

from __future__ import annotations

from swarm.errors import SwarmError

__all__ = ["DatabaseError", "PCEError"]


class PCEError(SwarmError):
    """An ensemble member failed, or an expansion could not be built."""


class DatabaseError(PCEError):
    """A coefficient database that cannot be read or fails its integrity checks."""
