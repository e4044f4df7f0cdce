"""One error family for the whole tool.

Every problem a user can cause (a bad file, a bad option, a state of the wrong shape) is raised as
a :class:`SarobError`. The command line turns it into a single red line and the error's
``exit_code``; library callers catch the base class.

Exit codes follow common CI practice, so a CI job can tell a failing gate from a broken run:

==== ====================================================================================
code meaning
==== ====================================================================================
0    success (every gate passed)
1    a gate failed (``report --fail-under``, or the report's consistency check)
2    usage error: an unknown or malformed option, or a value outside its range
3    bad input: a checkpoint, grid, state file, suite or configuration that cannot be used
4    consistency error: an attack beat a certificate (a bug; never expected)
5    a file or folder could not be read or written (an OS error: permissions, disk, path)
130  interrupted (Ctrl-C)
==== ====================================================================================
"""

from __future__ import annotations


class SarobError(Exception):
    """Base class of every error the tool reports to a user."""

    exit_code: int = 3


class UsageError(SarobError):
    """The command line or an option string is malformed."""

    exit_code = 2


class FileAccessError(SarobError):
    """A file or folder could not be read or written (permissions, a full disk, a bad path)."""

    exit_code = 5


class CheckpointError(SarobError):
    """A checkpoint is missing, corrupt, unsafe or of the wrong schema."""


class GridError(SarobError):
    """A grid specification is invalid (bounds, granularity, divisibility, size)."""


class StateError(SarobError):
    """States handed to the tool are malformed (shape, NaN, inf)."""


class ConfigError(SarobError):
    """An attack, training or report configuration is invalid for this model."""


class ConsistencyError(SarobError):
    """An attack changed an action with a perturbation smaller than the certificate.

    This means a bug in the certificate or in the attack; it is never expected.
    """

    exit_code = 4


class GridTooLargeError(GridError):
    """The grid has too many cells for a full sweep."""


class BoundsError(ConfigError):
    """A network has a layer that the bound propagation does not support."""


class NeedsGridError(ConfigError):
    """An option that works on cells (a grid strategy, maps, a granularity) was given a policy
    without an abstraction layer."""
