"""Sweeps, exact certificates, certificate maps and same-action regions.

The package is itself callable as :func:`certify`, so that ``sarob_audit.certify`` names both
this package and the function (``sarob_audit.certify(policy, states)`` and
``from sarob_audit.certify import certify`` both work):

>>> import sarob_audit
>>> pol = sarob_audit.AbstractPolicy.mlp(sarob_audit.Grid([0], [1], 0.5), (4,), 2, seed=0)
>>> sarob_audit.certify(pol, [[0.2]]).strategy.value
'global'
"""

import inspect
import sys
import types

from sarob_audit.certify.certificate import Certificates, Strategy, certify
from sarob_audit.certify.norms import Norm
from sarob_audit.certify.sweep import ActionTable, sweep

__all__ = ["ActionTable", "Certificates", "Norm", "Strategy", "certify", "sweep"]


class _CallableModule(types.ModuleType):
    """This package, callable as :func:`~sarob_audit.certify.certificate.certify`."""

    def __call__(self, *args, **kwargs) -> Certificates:
        return certify(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
__signature__ = inspect.signature(certify)
