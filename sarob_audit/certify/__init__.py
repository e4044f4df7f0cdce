"""Sweeps, exact certificates, certificate maps and same-action regions.

The package is itself callable as :func:`certify`, so that ``sarob_audit.certify`` names both
this package and the function (``sarob_audit.certify(policy, states)`` and
``from sarob_audit.certify import certify`` both work):

>>> import sarob_audit
>>> pol = sarob_audit.AbstractPolicy.mlp(sarob_audit.Grid([0], [1], 0.5), (4,), 2, seed=0)
>>> sarob_audit.certify(pol, [[0.2]]).strategy.value
'global'

The names below are loaded on first use, so that importing a light module of this package
(:mod:`.norms`, :mod:`.strategy`) does not import torch.
"""

import inspect
import sys
import types

from sarob_audit.lazy import lazy_exports

__all__ = [
    "ActionTable",
    "Certificates",
    "Certifier",
    "CertifyOptions",
    "Norm",
    "Strategy",
    "certify",
    "sweep",
]

#: Public name -> the module that defines it.
_HOMES = {
    "ActionTable": "sarob_audit.certify.sweep",
    "Certificates": "sarob_audit.certify.certifier",
    "Certifier": "sarob_audit.certify.certifier",
    "CertifyOptions": "sarob_audit.certify.strategy",
    "Norm": "sarob_audit.certify.norms",
    "Strategy": "sarob_audit.certify.strategy",
    "certify": "sarob_audit.certify.certificate",
}


_lazy_getattr, __dir__ = lazy_exports(globals(), _HOMES)


def __getattr__(name: str):
    if name == "__signature__":
        return inspect.signature(__getattr__("certify"))
    return _lazy_getattr(name)


class _CallableModule(types.ModuleType):
    """This package, callable as :func:`~sarob_audit.certify.certificate.certify`."""

    def __call__(self, *args, **kwargs):
        from sarob_audit.certify.certificate import certify

        return certify(*args, **kwargs)

    @property
    def sweep(self):
        """The sweep function, also once the submodule of that name is imported."""
        value = self.__dict__.get("sweep")
        if value is None or isinstance(value, types.ModuleType):
            from sarob_audit.certify.sweep import sweep as value
        return value

    @sweep.setter
    def sweep(self, value) -> None:
        # Importing the submodule ``sweep`` binds it here; the getter still gives the function.
        self.__dict__["sweep"] = value


sys.modules[__name__].__class__ = _CallableModule
