"""A report run sweeps the policy once (certify and attacks share the table), and never when local."""

from __future__ import annotations

from sarob_audit.audit.pipeline import AuditConfig, run_audit
from sarob_audit.certify import certificate
from sarob_audit.certify.certificate import Strategy
from sarob_audit.certify.strategy import CertifyOptions
from sarob_audit.certify.sweep import sweep

from .conftest import velocity_policy


def _count_sweeps(monkeypatch) -> list[int]:
    calls: list[int] = []

    def counting(policy, **kwargs):
        calls.append(1)
        return sweep(policy, **kwargs)

    monkeypatch.setattr(certificate, "sweep", counting)  # every run's sweep goes through it
    return calls


def _report(quick_suite, strategy):
    config = AuditConfig(
        episodes=2, seed=3, eps=(0.01,), suite=quick_suite, options=CertifyOptions(strategy)
    )
    return run_audit(velocity_policy(), config)


def test_a_global_report_sweeps_once(quick_suite, monkeypatch):
    calls = _count_sweeps(monkeypatch)
    report = _report(quick_suite, Strategy.GLOBAL)
    assert len(calls) == 1
    assert report.certification.strategy == "global" and report.attacks is not None


def test_a_local_report_never_sweeps(quick_suite, monkeypatch):
    calls = _count_sweeps(monkeypatch)
    report = _report(quick_suite, Strategy.LOCAL)
    assert calls == []
    assert report.certification.strategy == "local" and report.attacks is not None
