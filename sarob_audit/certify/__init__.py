"""Sweeps, exact certificates, certificate maps and same-action regions."""

from sarob_audit.certify.certificate import Certificates, Strategy, certify
from sarob_audit.certify.norms import Norm
from sarob_audit.certify.sweep import ActionTable, sweep

__all__ = ["ActionTable", "Certificates", "Norm", "Strategy", "certify", "sweep"]
