"""Fakes for the report tests: a small MountainCar policy, a quick suite, a hand-made report."""

from __future__ import annotations

import os

import numpy as np
import pytest
from typer.testing import CliRunner

import fakes
from sarob_audit import AbstractPolicy, save
from sarob_audit.cli.app import app
from sarob_audit.reports.model import (
    AttackRow,
    Attacks,
    AuditReport,
    BallView,
    Certification,
    CertifiedAt,
    CertifiedState,
    Check,
    GateResult,
    GridInfo,
    Maps,
    MapSlice,
    ModelCard,
    Note,
    Region,
    ThreatSection,
    Verdict,
)

#: A quick suite: one noise row, two short PGD rows and the exact cell attack.
QUICK_SUITE = """\
[suite]
name = "quick"
env_id = "MountainCar-v0"

[[attack]]
kind = "gaussian"
sigma = [0.005]

[[attack]]
kind = "pgd"
eps = [0.005, 0.01]
steps = 3

[[attack]]
kind = "cell"
eps = [0.01]
"""


def velocity_policy() -> AbstractPolicy:
    """The MountainCar velocity policy, tilted to the right as the position grows: three
    same-action regions, episodes of about 125 steps."""
    policy = fakes.velocity_policy(tilt=0.4)
    policy.info = {"algorithm": "hand-set weights", "note": "a | pipe and <b>markup</b>"}
    return policy


@pytest.fixture(scope="session")
def mc_model(tmp_path_factory):
    """The velocity policy saved as a checkpoint."""
    path = tmp_path_factory.mktemp("model") / "velocity.pt"
    save(velocity_policy(), path)
    return path


@pytest.fixture(scope="session")
def quick_suite(tmp_path_factory):
    path = tmp_path_factory.mktemp("suite") / "quick.toml"
    path.write_text(QUICK_SUITE, encoding="utf-8")
    return path


def invoke(*args, env: dict | None = None):
    """Run the CLI in-process; a traceback in the output is always a failure."""
    result = CliRunner().invoke(app, [str(a) for a in args], env=env)
    assert "Traceback" not in result.output, result.output
    return result


@pytest.fixture(scope="session")
def run_cli():
    """``run_cli("report", ...)``: the CLI in-process, returning click's result."""
    return invoke


@pytest.fixture(scope="session")
def report_args(mc_model, quick_suite):
    """Arguments of a quick full report run (certification, maps, attacks)."""
    return [mc_model, "--suite", quick_suite, "--episodes", 2, "--seed", 3, "--eps", "0.005,0.01"]


@pytest.fixture(scope="session")
def full_report(tmp_path_factory, report_args):
    """One quick report folder, made once per test session (read-only for tests)."""
    out = tmp_path_factory.mktemp("full") / "velocity"
    env = {k: v for k, v in os.environ.items() if k != "GITHUB_STEP_SUMMARY"}
    result = invoke(
        "report", *report_args, "--out", out, "--fail-under", "certified@0.005>=0.5", env=env
    )
    assert result.exit_code == 0, result.output
    return out


# --------------------------------------------------------------- a hand-made report
def tiny_report(*, failing: bool = True) -> AuditReport:
    """A small, fully fixed report (no run-dependent values) for literal renderer tests."""
    gates = [
        GateResult(
            "return[pgd eps=0.05]>=-150",
            "return[pgd eps=0.05]",
            ">=",
            "-150",
            -160.25,
            "-160.2",
            False,
        ),
        GateResult("certified@0.01>=0.9", "certified@0.01", ">=", "0.9", 0.9375, "0.938", True),
    ]
    if not failing:
        gates = gates[1:]
    grid = GridInfo((0.0, 0.0), (1.0, 1.0), (0.5, 0.5), (2, 2), 4, ("x", "y"))
    card = ModelCard(
        checkpoint="tiny.pt",
        env_id="Tiny-v0",
        algorithm="dqn",
        grid=grid,
        action_semantics="discrete, 2 actions (left, right), argmax (ties to the lowest index)",
        action_labels=("left", "right"),
        architecture="MLP 4-2, relu",
        provenance={"steps": "1000", "note": "a | b <i>"},
        tensor_sha256="ab" * 32,
        file_sha256="cd" * 32,
        versions={"sarob-audit": "0.1.0", "torch": "2.13"},
        command="sarob-audit report tiny.pt --fail-under 'certified@0.01>=0.9'",
    )
    threat = ThreatSection(
        norm="inf",
        weights=(1.0, 1.0),
        weights_kind="unit",
        units="eps is the l_inf norm of delta in the state's own units (w = 1)",
        action_kind="discrete",
        tau=None,
        out_of_bounds="clamped into the edge cells",
        bpda_attacks=("pgd eps=0.05",),
        episodes=2,
        seed=0,
        seeds=(0, 1),
        states_source="16 states visited in 2 seeded episodes of Tiny-v0 (seeds 0, 1)",
    )
    cert = Certification(
        strategy="global",
        exact=True,
        not_exact=0,
        states=16,
        min=0.0625,
        median=0.25,
        mean=float("inf"),
        certified=(CertifiedAt(0.01, 0.9375),),
        radii=np.array([0.0625] + [0.25] * 14 + [np.inf]),
        smallest=(CertifiedState(3, (0.4375, 0.25), (0, 0), 0, 0.0625, True, (0.5, 0.25), 1),),
    )
    plane = MapSlice(
        dims=(0, 1),
        x_edges=(0.0, 0.5, 1.0),
        y_edges=(0.0, 0.5, 1.0),
        fixed=(),
        through=3,
        actions=np.array([[0, 0], [1, 1]]),
        regions=np.array([[0, 0], [1, 1]]),
        certificates=np.array([[0.25, 0.25], [0.25, 0.25]]),
    )
    maps = Maps(
        slices=(plane,),
        dims_reason="the grid is two-dimensional, so the map shows all of it",
        region_count=2,
        regions=(Region(0, 0, 2), Region(1, 1, 2)),
        ball=BallView(
            3, (0, 1), (0.4375, 0.25), 0, (1.0, 1.0), 0.0625, (0.5, 0.25), 0.0625, (0.5, 0.25)
        ),
    )
    rows = (
        AttackRow(
            "clean",
            "clean",
            {},
            None,
            None,
            -120.0,
            2.0,
            -122.0,
            (-118.0, -122.0),
            0.0,
            0.0,
            False,
            0,
        ),
        AttackRow(
            "pgd",
            "pgd eps=0.05",
            {"eps": 0.05, "steps": 10.0},
            "eps",
            0.05,
            -160.25,
            10.25,
            -170.5,
            (-150.0, -170.5),
            0.125,
            0.05,
            True,
            0,
        ),
    )
    attacks = Attacks(
        "tiny suite", rows, Check("consistency", True, "0 violations", "no violation"), ()
    )
    return AuditReport(
        title="tiny",
        verdict=Verdict(tuple(gates), (attacks.consistency,)),
        threat_model=threat,
        model=card,
        certification=cert,
        maps=maps,
        attacks=attacks,
        notes=(Note("warning", "pgd eps=0.05 is weaker than random noise"), Note("info", "a | b")),
        volatile={},
    )


@pytest.fixture
def tiny():
    return tiny_report()
