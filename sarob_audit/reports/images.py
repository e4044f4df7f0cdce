"""The report of an image audit: Markdown, and one self-contained HTML file with PNG figures.

For a few frames (those with the smallest certified lower bounds) the figure shows the frame
(its last channel, the newest of stacked frames), the pixels that can change cell at each budget,
and the PGD perturbation at the largest budget with its effect on the action and Q values. The
figures are PNG (small, about 20-40 KB each) embedded as ``data:`` URIs, so the page requests
nothing.
"""

from __future__ import annotations

import base64
import html
import io

import numpy as np

from sarob_audit.audit.image_results import ImageAuditResult


def _fmt(x: float) -> str:
    return "inf" if not np.isfinite(x) else f"{x:.4g}"


def _tables(r: ImageAuditResult) -> list[tuple[str, list[str], list[list[str]]]]:
    lo, up = r.lower, r.upper
    found = np.isfinite(up)
    summary = [
        ["frames", str(len(lo))],
        [
            "lower bound (pixels): min / median / mean",
            f"{_fmt(lo.min())} / {_fmt(np.median(lo))} / {_fmt(lo.mean())}",
        ],
        ["verified adversarial frames", f"{int(found.sum())} of {len(lo)}"],
        ["intervals proved exact", str(r.exact)],
        ["bounds", f"{r.relaxation}, radii examined up to {r.r_max:g} pixels"],
        [
            "certify time",
            f"{r.certify_seconds:.2f} s ({len(lo) / max(r.certify_seconds, 1e-9):.1f} frames/s)",
        ],
    ]
    certs = [
        [
            f"{row.eps_pixels:g}/255",
            f"{row.certified:.1%}",
            f"{row.mean_radius:.3g}",
            f"{row.changeable_mean:.1f}",
        ]
        for row in r.rows
    ]
    attacks = [
        [a.attack, f"{a.eps_pixels:g}/255", f"{a.changed:.1%}", f"{a.mean_linf:.3g}"]
        for a in r.attacks
    ]
    out = [
        ("Summary", ["", ""], summary),
        (
            "Certificates per budget",
            [
                "eps",
                "ACR (certified share)",
                "mean radius (truncated, pixels)",
                "pixels that can change cell (mean)",
            ],
            certs,
        ),
        (
            "Attacks on the audited frames",
            ["attack", "eps", "action changed", "mean l_inf (pixels)"],
            attacks,
        ),
    ]
    if r.episodes:
        eps = [
            [
                e.attack,
                f"{e.eps_pixels:g}/255",
                f"{e.mean_return:.2f} ± {e.std_return:.2f}",
                str(e.episodes),
                f"{e.action_change_rate:.1%}",
                f"{e.steps_per_second:.1f}",
            ]
            for e in r.episodes
        ]
        out.append(
            (
                "Episodes (seeded, same seeds for every row)",
                ["attack", "eps", "return", "episodes", "action changed", "env steps/s"],
                eps,
            )
        )
    return out


def render_markdown(r: ImageAuditResult) -> str:
    lines = [
        f"# Image audit: {r.model.get('env_id') or 'frames'}",
        "",
        f"Model `{r.model.get('path')}`, {r.model.get('grid')}.",
        "",
    ]
    for title, head, rows in _tables(r):
        lines += [f"## {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(row) + " |" for row in rows]
        lines.append("")
    lines += [f"- {n}" for n in r.notes]
    return "\n".join(lines) + "\n"


def frame_png(r: ImageAuditResult, k: int) -> bytes:
    """The figure of ``r.figures[k]`` as PNG bytes."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    f = r.figures[k]
    n = len(r.budgets)
    fig = Figure(figsize=(2.0 * (n + 3), 2.4), dpi=72)
    axes = fig.subplots(1, n + 3)
    last = f.frame[-1]
    axes[0].imshow(last, cmap="gray", vmin=0, vmax=255)
    axes[0].set_title(f"frame {f.index} (action {f.action})", fontsize=8)
    for j, b in enumerate(r.budgets):
        mask = f.changeable[j].any(axis=0)
        axes[1 + j].imshow(last, cmap="gray", vmin=0, vmax=255)
        axes[1 + j].imshow(np.ma.masked_where(~mask, mask), cmap="autumn", alpha=0.8)
        axes[1 + j].set_title(f"{int(mask.sum())} px change cell\nat {b:g}/255", fontsize=8)
    delta = (f.pgd - f.frame)[-1]
    lim = max(float(np.abs(delta).max()), 1e-9)
    axes[n + 1].imshow(delta, cmap="RdBu", vmin=-lim, vmax=lim)
    axes[n + 1].set_title(f"PGD delta at {max(r.budgets):g}/255", fontsize=8)
    xs = np.arange(len(f.q_clean))
    axes[n + 2].bar(xs - 0.2, f.q_clean, 0.4, label="clean")
    axes[n + 2].bar(xs + 0.2, f.q_pgd, 0.4, label="PGD")
    axes[n + 2].set_title(f"Q: action {f.action} -> {f.pgd_action}", fontsize=8)
    axes[n + 2].legend(fontsize=6)
    for ax in axes[: n + 2]:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


CSP = "default-src 'none'; style-src 'unsafe-inline'; img-src data:"


def render_html(r: ImageAuditResult) -> str:
    esc = html.escape
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<meta http-equiv='Content-Security-Policy' content=\"{CSP}\">",
        f"<title>Image audit: {esc(str(r.model.get('env_id')))}</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}"
        "table{border-collapse:collapse;margin:8px 0}td,th{border:1px solid #ccc;padding:3px 8px}"
        "img{max-width:100%}</style></head><body>",
        f"<h1>Image audit: {esc(str(r.model.get('env_id') or 'frames'))}</h1>",
        f"<p>Model <code>{esc(str(r.model.get('path')))}</code>, {esc(str(r.model.get('grid')))}; "
        f"frames: {esc(r.frames_source)}.</p>",
    ]
    for title, head, rows in _tables(r):
        parts.append(f"<h2>{esc(title)}</h2><table><tr>")
        parts += [f"<th>{esc(h)}</th>" for h in head]
        parts.append("</tr>")
        for row in rows:
            parts.append("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in row) + "</tr>")
        parts.append("</table>")
    if r.figures:
        parts.append("<h2>Frames with the smallest certificates</h2>")
        for k in range(len(r.figures)):
            data = base64.b64encode(frame_png(r, k)).decode("ascii")
            parts.append(
                f"<p><img alt='frame {r.figures[k].index}' src='data:image/png;base64,{data}'></p>"
            )
    parts.append("<ul>" + "".join(f"<li>{esc(n)}</li>" for n in r.notes) + "</ul></body></html>")
    return "\n".join(parts)
