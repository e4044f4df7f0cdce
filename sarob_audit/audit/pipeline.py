"""Run an audit: collect states, certify them, draw the maps, attack; return one typed result.

The pipeline never computes a certificate or an attack its own way. It calls the same library
functions as ``sarob-audit certify`` and ``sarob-audit attack`` and keeps their results typed
(:class:`~sarob_audit.certify.document.CertifyRecord`,
:class:`~sarob_audit.attacks.document.AttackRecord`). Results saved earlier by ``certify --json``
and ``attack --json`` decode into the same types and can stand in for a run
(:func:`run_audit`'s ``certificates`` and ``attacks``), and the report shows exactly their
numbers. Rendering is :mod:`sarob_audit.reports`' job::

    result = run_audit(policy, AuditConfig(threat=ThreatModel.for_policy(policy, "inf")))
    report = assemble(result, checkpoint="model.pt", command="...")   # sarob_audit.reports
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sarob_audit.attacks.document import AttackRecord
from sarob_audit.audit.maps import build_maps
from sarob_audit.audit.results import DEFAULT_EPS, AuditResult, Note
from sarob_audit.audit.states import visited_states
from sarob_audit.audit.suite import run_suite
from sarob_audit.backends import Executor
from sarob_audit.certify.certificate import action_table, certify
from sarob_audit.certify.document import CertifyRecord
from sarob_audit.certify.strategy import CertifyOptions
from sarob_audit.certify.sweep import ActionTable
from sarob_audit.core.policy import AbstractPolicy, is_plain, require_grid
from sarob_audit.core.threat import ThreatModel
from sarob_audit.errors import ConfigError
from sarob_audit.progress import Progress, null_progress


@dataclass(frozen=True)
class AuditConfig:
    """What to compute (the command line's options, parsed and merged with a suite's)."""

    threat: ThreatModel | None = None
    """Norm, weights and ``tau`` of certificates and attacks (None: the policy's defaults)."""
    options: CertifyOptions = field(default_factory=CertifyOptions)
    """How certificates are computed (strategy and the local cell budget)."""
    eps: tuple[float, ...] = DEFAULT_EPS
    """Budgets at which the certified fraction is reported (and the default attacks' budgets)."""
    extra_eps: tuple[float, ...] = ()
    """More budgets to certify at, for example those that CI gates name."""
    episodes: int = 20
    """Seeded episodes: their visited states are certified and every attack replays them."""
    seed: int = 0
    """Episode ``i`` is reset with ``seed + i``."""
    top: int = 5
    """How many smallest-certificate states to list."""
    dims: tuple[int, int] | None = None
    """Grids with more than two dimensions: the pair of dimensions the maps show."""
    slices: int = 3
    """Grids with more than two dimensions: how many slices (one per chosen state)."""
    suite: Path | None = None
    """Attack suite file; None runs the default attacks (see :mod:`sarob_audit.audit.suite`)."""
    attacks: bool = True
    """Whether to run the attack suite at all."""

    @property
    def all_eps(self) -> tuple[float, ...]:
        """The budgets to certify at: :attr:`eps` and :attr:`extra_eps`, sorted."""
        return tuple(sorted({*self.eps, *self.extra_eps}))

    def threat_for(self, policy: AbstractPolicy) -> ThreatModel:
        """:attr:`threat`, or the policy's default threat model."""
        return self.threat if self.threat is not None else ThreatModel.for_policy(policy)


def model_sha(policy: AbstractPolicy) -> str:
    from sarob_audit.core.checkpoint import policy_sha256

    return policy.source.sha256 if policy.source else policy_sha256(policy)


def check_same_model(card: dict, policy: AbstractPolicy, what: str) -> None:
    """Raise :class:`ConfigError` when saved results are about another model than ``policy``."""
    theirs = (card or {}).get("sha256")
    ours = model_sha(policy)
    if theirs != ours:
        raise ConfigError(
            f"the {what} document is about the model with tensor SHA-256 {str(theirs)[:12]}..., "
            f"but MODEL has {ours[:12]}...: pass the checkpoint the document was made from"
        )


def check_saved(
    policy: AbstractPolicy, certificates: CertifyRecord | None, attacks: AttackRecord | None
) -> None:
    """Saved results must be about ``policy`` (checked before any work)."""
    if attacks is not None:
        check_same_model(attacks.model, policy, "attack")
    if certificates is not None:
        check_same_model(certificates.model, policy, "certify")


def file_sha256(policy: AbstractPolicy) -> str | None:
    """SHA-256 of the checkpoint file's bytes, when the policy was loaded from a file."""
    path = getattr(policy.source, "path", None)
    if path is None or not Path(path).is_file():
        return None
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def run_certification(
    policy: AbstractPolicy,
    config: AuditConfig,
    threat: ThreatModel,
    table: ActionTable | None,
    progress: Progress,
    executor: Executor | None = None,
) -> tuple[CertifyRecord, np.ndarray]:
    """Certificates of the visited states (what ``certify --json`` would print), and the states."""
    states, source = visited_states(
        policy,
        config.episodes,
        config.seed,
        table=table,
        strategy=config.options.strategy,
        no_env_hint="pass --certify-json with certificates of given states",
        executor=executor,
    )
    certs = certify(
        policy, states, threat, config.options, table=table, executor=executor, progress=progress
    )
    record = CertifyRecord.from_certificates(
        policy, certs, eps=config.all_eps, source=source, top=config.top
    )
    return record, states


def _out_of_bounds_note(policy: AbstractPolicy, states: np.ndarray) -> Note | None:
    if is_plain(policy):  # raw observations: nothing is clamped
        return None
    low, high = policy.grid.low_array, policy.grid.high_array
    outside = np.any((states < low) | (states >= high), axis=1)
    count = int(outside.sum())
    if not count:
        return None
    return Note(
        "info",
        f"{count} of {len(states)} visited states lie outside the grid bounds (or on the upper "
        "bound) and were clamped into the edge cells, as the abstraction layer does.",
    )


def run_audit(
    policy: AbstractPolicy,
    config: AuditConfig,
    *,
    certificates: CertifyRecord | None = None,
    attacks: AttackRecord | None = None,
    progress: Progress | None = None,
    executor: Executor | None = None,
) -> AuditResult:
    """Certify, draw the maps and attack, in that order, sweeping the policy at most once.

    Args:
        policy: the audited policy.
        config: what to compute.
        certificates: saved certificates (``certify --json``) to use instead of certifying.
        attacks: saved attack results (``attack --json``) to use instead of attacking.
        progress: optional progress reporter.
        executor: where the units of work run (default: this process); the results are the
            same on every backend.
    """
    progress = progress or null_progress()
    t0 = time.perf_counter()
    check_saved(policy, certificates, attacks)
    if is_plain(policy) and config.dims is not None:  # fail before any work
        require_grid(policy, "--dims (maps of grid cells)")
    threat = config.threat_for(policy)
    timing: dict[str, float] = {}
    notes: list[Note] = []
    table = action_table(policy, config.options.strategy, progress=progress, executor=executor)
    if table is not None:
        timing["sweep_s"] = table.seconds
    work = (policy, config, threat, table, progress, executor)

    if certificates is None:
        certificates, states = _timed(timing, "certify_s", lambda: run_certification(*work))
        note = _out_of_bounds_note(policy, states)
        if note:
            notes.append(note)
    maps, map_notes = _timed(
        timing,
        "maps_s",
        lambda: build_maps(policy, table, certificates, dims=config.dims, slices=config.slices),
    )
    notes.extend(map_notes)
    if attacks is None and config.attacks:
        attacks = _timed(timing, "attacks_s", lambda: run_suite(*work))

    timing["total_s"] = time.perf_counter() - t0
    return AuditResult(
        certification=certificates,
        attacks=attacks,
        maps=maps,
        notes=tuple(notes),
        file_sha256=file_sha256(policy),
        timing=timing,
    )


def _timed(timing: dict[str, float], key: str, step):
    """``step()``, with its wall time in seconds recorded as ``timing[key]``."""
    t = time.perf_counter()
    result = step()
    timing[key] = time.perf_counter() - t
    return result
