"""``sarob-audit models``: the bundled models, one line each."""

from __future__ import annotations

from rich.markup import escape

from sarob_audit.cli.common import handle_errors, out
from sarob_audit.models import DEFAULT_MODEL, bundled_models
from sarob_audit.numbers import number


def evaluation_certificate(ev: dict) -> tuple[str, str]:
    """``(label, value)`` of a recorded evaluation's median certificate, as ``models`` and
    ``train`` show it: which norm and weights, over which states, and whether it is a lower bound
    (a sample searched per state with some inexact; image frames, bounded without an attack)."""
    norm = "l_inf" if ev.get("norm", "inf") == "inf" else f"l_{ev['norm']}"
    weights = ev.get("weights", "unit")
    weights = weights if weights.endswith("units") else f"{weights} weights"
    lower = ev.get("weights") == "pixel units"
    where = f"{ev['episodes']} episodes"
    if "certified_states" in ev:  # an even sample of the visited states, searched per state
        lower = ev["exact_share"] < 1
        where = (
            f"{ev['certified_states']} of {ev['states']} visited states, "
            f"{ev['exact_share']:.0%} exact"
        )
    label = f"median {norm} certificate" + (" (lower bound)" if lower else "")
    return label, f"{number(ev['median_certificate'])} ({weights}, {where})"


def model_line(name: str, meta: dict, width: int = 26) -> str:
    """``name  env  algo  return ...  median certificate ...`` from a checkpoint's recorded
    evaluation (the one its training wrote: seeded episodes, the states they visited)."""
    info = meta.get("info", {})
    ev = info.get("evaluation") or {}
    algo = info.get("algo", "?")
    if ev:
        ret = f"return {ev['mean_return']:.1f} ± {ev['std_return']:.1f}"
        cert = " ".join(evaluation_certificate(ev))
    else:
        ret, cert = "return not recorded", "certificate not recorded"
    default = "  (default)" if name == DEFAULT_MODEL else ""
    return f"{name:<{width}} {meta.get('env_id', '?'):<20} {algo:<5} {ret:<22} {cert}{default}"


@handle_errors
def models() -> None:
    """List the bundled models: environment, algorithm, recorded return and median certificate."""
    from sarob_audit.core.checkpoint import load_meta  # torch: reads each checkpoint safely

    models = bundled_models()
    width = max((len(name) for name in models), default=0)
    for name, path in models.items():
        meta, _ = load_meta(path)
        out.print(escape(model_line(name, meta, width)), highlight=False)
