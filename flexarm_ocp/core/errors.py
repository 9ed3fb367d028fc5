"""Exceptions raised by flexarm_ocp for bad input.

Every error a user can cause by giving wrong data derives from :class:`FlexarmError`, whose
message is one readable line: what is wrong, where, and what is allowed.  The command line
prints that line to stderr and exits with status 2.
"""


class FlexarmError(Exception):
    """Base class of every error caused by bad user input."""


class ArmConfigError(FlexarmError, ValueError):
    """An arm description (dict, TOML file or constructor argument) is invalid."""


class ModelInputError(FlexarmError, ValueError):
    """A model, simulation or planning call got an argument of the wrong shape or value."""
