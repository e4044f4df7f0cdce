"""One error family for the whole tool.

Every problem a user can cause (a bad file, a bad option, a state of the wrong shape) is raised as
a :class:`SarobError`. The command line turns it into a single red line and the error's
``exit_code``; library callers catch the base class.

Exit codes follow common CI practice: 0 pass, 1 a gate failed, 2 usage error, 3 bad input.
"""

from __future__ import annotations


class SarobError(Exception):
    """Base class of every error the tool reports to a user."""

    exit_code: int = 3


class UsageError(SarobError):
    """The command line or an option string is malformed."""

    exit_code = 2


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
