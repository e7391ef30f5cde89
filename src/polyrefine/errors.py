"""The project's own exceptions (docs/design.md#errors).

Every check of user input raises :class:`InputError` or a subclass; it
derives from :class:`ValueError`, so ``except ValueError`` keeps working.
The command line turns exactly these (and :class:`OSError` naming a file)
into one line on stderr with exit status 2; any other exception is a bug and
shows its traceback.
"""

from __future__ import annotations

__all__ = ["InputError", "MeshError", "ModelError"]


class InputError(ValueError):
    """Bad input given to polyrefine: the message names what is wrong."""


class MeshError(InputError):
    """A mesh is not valid; the message names the offending cell or point."""


class ModelError(InputError):
    """A classifier model file is missing, malformed or does not match its metadata."""
