"""Training abstraction-layer policies, nominal or certificate-guided.

Every algorithm lives in its own module and exposes ``train(config, *, seed) -> TrainResult``;
all of them add the same robust term from :mod:`sarob_audit.train.robust`.
"""

from sarob_audit.train.common import TrainLog, TrainResult
from sarob_audit.train.robust import CertificateGuide, RobustConfig, eq6_loss, robust_loss

__all__ = ["CertificateGuide", "RobustConfig", "TrainLog", "TrainResult", "eq6_loss", "robust_loss"]
