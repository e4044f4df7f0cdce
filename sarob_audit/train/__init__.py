"""Training abstraction-layer policies, nominal or certificate-guided.

Every algorithm lives in its own module and exposes ``train(config, *, seed) -> TrainResult``;
all of them add the same robust term from :mod:`sarob_audit.train.robust`. Names load on first
use, so that the light module :mod:`.settings` imports without torch.
"""

from sarob_audit.lazy import lazy_exports

#: Public name -> the module that defines it.
_HOMES = {
    "CertificateGuide": "sarob_audit.train.robust",
    "RobustConfig": "sarob_audit.train.settings",
    "TrainLog": "sarob_audit.train.common",
    "TrainResult": "sarob_audit.train.common",
    "eq6_loss": "sarob_audit.train.robust",
    "robust_loss": "sarob_audit.train.robust",
}

__getattr__, __dir__ = lazy_exports(globals(), _HOMES)

__all__ = ["CertificateGuide", "RobustConfig", "TrainLog", "TrainResult", "eq6_loss", "robust_loss"]
