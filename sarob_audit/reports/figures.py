"""The report's figures: functions from report data to a matplotlib ``Figure`` (Agg, no pyplot).

Colours are colour-blind safe: discrete actions use the Okabe-Ito palette, continuous values and
certificates the cividis colour map. Each figure has a text alternative and a data table beside
it in the report (see :mod:`sarob_audit.reports.content`); the figures themselves add nothing
that is not in the report model.

:func:`figure_svg` turns a figure into an inline ``<svg>`` element with deterministic ids and no
creation date, so the same report always gives the same page.
"""

from __future__ import annotations

import functools
import io
import re
from typing import TYPE_CHECKING

import numpy as np

from sarob_audit.numbers import number, vector
from sarob_audit.reports.model import (
    AttackRow,
    Attacks,
    BallView,
    Certification,
    MapSlice,
    ModelCard,
)

if TYPE_CHECKING:
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

# matplotlib is imported inside the functions that draw: the helpers below (names, titles) serve
# the text renderers too, which then load no plotting library.

#: Okabe-Ito colours (black last), safe for the common forms of colour blindness.
OKABE_ITO = ("#E69F00", "#56B4E9", "#009E73", "#F0E442", "#0072B2", "#D55E00", "#CC79A7", "#000000")

#: How a state is marked on a map: a white cross with a black edge.
CROSS = {
    "marker": "X",
    "color": "white",
    "markeredgecolor": "black",
    "markersize": 9,
    "linestyle": "none",
}

#: Colour of cells with an infinite certificate (no cell's action differs).
INF_COLOUR = "#D9D9D9"

_RC = {
    "svg.hashsalt": "sarob-audit",
    "svg.fonttype": "none",
    "font.size": 9,
    "axes.titlesize": 10,
    "image.interpolation": "none",
}


def _styled(func):
    """Build the figure under the report's matplotlib settings."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        from matplotlib import rc_context

        with rc_context(_RC):
            return func(*args, **kwargs)

    return wrapper


#: Axes rectangle (left, bottom, width, height) leaving the right side for legends and colour bars.
_MAIN = (0.11, 0.12, 0.58, 0.76)
#: Where a colour bar goes beside :data:`_MAIN`.
_CBAR = (0.72, 0.12, 0.025, 0.76)


def _figure(width: float = 6.4, height: float = 4.2) -> Figure:
    """A figure on the Agg canvas. Axes are placed by hand: a layout engine would double the
    drawing time, and re-rendering a report from ``results.json`` is meant to be quick."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def _main_axes(fig: Figure):
    return fig.add_axes(_MAIN)


def _colorbar(fig: Figure, mappable, label: str) -> None:
    fig.colorbar(mappable, cax=fig.add_axes(_CBAR), label=label)


def _legend_right(ax, **kwargs) -> None:
    ax.legend(
        loc="upper left",
        bbox_to_anchor=(1.02, 1.0),
        fontsize=8,
        frameon=False,
        borderaxespad=0.0,
        **kwargs,
    )


def action_colours(n: int) -> list[str]:
    """One colour per discrete action: Okabe-Ito, or cividis samples beyond eight actions."""
    if n <= len(OKABE_ITO):
        return list(OKABE_ITO[:n])
    from matplotlib import colormaps

    return [colormaps["cividis"](x) for x in np.linspace(0, 1, n)]


def action_name(action, labels) -> str:
    """``2 (right)`` for a named discrete action, the vector for a continuous one."""
    if isinstance(action, tuple):
        return vector(action)
    if labels and 0 <= action < len(labels):
        return f"{action} ({labels[action]})"
    return str(action)


def _extent(s: MapSlice) -> list[float]:
    return [s.x_edges[0], s.x_edges[-1], s.y_edges[0], s.y_edges[-1]]


def _axis_labels(ax, s: MapSlice, card: ModelCard) -> None:
    ax.set_xlabel(f"{card.grid.labels[s.dims[0]]} (dim {s.dims[0]})")
    ax.set_ylabel(f"{card.grid.labels[s.dims[1]]} (dim {s.dims[1]})")


def slice_title(s: MapSlice) -> str:
    """``velocity in [0.01, 0.02)`` for each fixed dimension; empty for a 2-D grid."""
    return ", ".join(f"{f.label} in [{number(f.low)}, {number(f.high)})" for f in s.fixed)


def _region_borders(s: MapSlice) -> LineCollection:
    """Segments between face-adjacent cells of different regions."""
    from matplotlib.collections import LineCollection

    lab = s.regions
    xe, ye = np.asarray(s.x_edges), np.asarray(s.y_edges)
    segs = []
    for i, j in zip(*np.nonzero(lab[1:, :] != lab[:-1, :])):
        segs.append([(xe[i + 1], ye[j]), (xe[i + 1], ye[j + 1])])
    for i, j in zip(*np.nonzero(lab[:, 1:] != lab[:, :-1])):
        segs.append([(xe[i], ye[j + 1]), (xe[i + 1], ye[j + 1])])
    return LineCollection(segs, colors="black", linewidths=0.7)


def _draw_actions(
    ax, s: MapSlice, card: ModelCard, discrete: bool, alpha: float = 1.0, window=None
):
    """Colour cells by action; with ``window=(xlim, ylim)`` the edge cells reach out to it,
    because states beyond the grid bounds are clamped into the edge cells."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    if discrete:
        n = max(int(s.actions.max()) + 1, len(card.action_labels or ()))
        cmap = ListedColormap(action_colours(n))
        kwargs = {"cmap": cmap, "vmin": -0.5, "vmax": n - 0.5, "alpha": alpha}
    else:
        kwargs = {"cmap": "cividis", "alpha": alpha}
    if window is None:
        im = ax.imshow(s.actions.T, origin="lower", extent=_extent(s), aspect="auto", **kwargs)
    else:
        (x0, x1), (y0, y1) = window
        xe = np.array(s.x_edges)
        ye = np.array(s.y_edges)
        xe[0], xe[-1] = min(xe[0], x0), max(xe[-1], x1)
        ye[0], ye[-1] = min(ye[0], y0), max(ye[-1], y1)
        im = ax.pcolormesh(xe, ye, s.actions.T, rasterized=True, **kwargs)
    if not discrete:
        return [], im
    present = sorted(int(a) for a in np.unique(s.actions))
    return [Patch(color=cmap(a), label=action_name(a, card.action_labels)) for a in present], None


@_styled
def action_map(s: MapSlice, card: ModelCard, *, discrete: bool, state=None) -> Figure:
    """The action of every cell of a slice, with same-action region borders and a chosen state."""
    from matplotlib.patches import Patch

    fig = _figure()
    ax = _main_axes(fig)
    handles, im = _draw_actions(ax, s, card, discrete)
    if s.regions is not None:
        ax.add_collection(_region_borders(s))
        handles.append(Patch(facecolor="none", edgecolor="black", label="region border"))
    if state is not None:
        ax.plot(state[s.dims[0]], state[s.dims[1]], **CROSS, label="chosen state")
        handles.append(ax.lines[-1])
    _axis_labels(ax, s, card)
    extra = slice_title(s)
    ax.set_title("actions and same-action regions" + (f"\n{extra}" if extra else ""))
    if im is not None:
        _colorbar(fig, im, "action (first component)")
        if handles:
            ax.legend(handles=handles, loc="upper left", fontsize=8)
    elif handles:
        _legend_right(ax, handles=handles)
    return fig


@_styled
def certificate_heatmap(s: MapSlice, card: ModelCard, norm_label: str) -> Figure:
    """The certificate of every cell centre of a slice; infinite certificates in grey."""
    from matplotlib import colormaps
    from matplotlib.patches import Patch

    fig = _figure()
    ax = _main_axes(fig)
    values = np.ma.masked_invalid(np.where(np.isinf(s.certificates), np.nan, s.certificates))
    cmap = colormaps["cividis"].with_extremes(bad=INF_COLOUR)
    im = ax.imshow(values.T, origin="lower", extent=_extent(s), aspect="auto", cmap=cmap, vmin=0.0)
    _colorbar(fig, im, f"certificate of the cell centre ({norm_label})")
    if np.isinf(s.certificates).any():
        fig.legend(
            handles=[Patch(color=INF_COLOUR, label="no differing cell (inf)")],
            loc="lower right",
            fontsize=8,
            frameon=False,
        )
    _axis_labels(ax, s, card)
    extra = slice_title(s)
    ax.set_title("certificate heatmap" + (f"\n{extra}" if extra else ""))
    return fig


def ball_window(b: BallView, s: MapSlice) -> tuple[tuple[float, float], tuple[float, float]]:
    """The close-up's limits: three certificate radii around the state, so the balls and the
    witnesses are visible at any radius; two and a half cells where no radius is finite or
    positive."""
    i, j = b.dims
    x, y = b.state[i], b.state[j]
    wx, wy = b.weights[i], b.weights[j]
    finite = [r for r in (b.radius_inf, b.radius_2) if np.isfinite(r) and r > 0]
    if finite:
        r = max(finite)
        hx, hy = 3 * r * wx, 3 * r * wy
    else:
        hx, hy = 2.5 * (s.x_edges[1] - s.x_edges[0]), 2.5 * (s.y_edges[1] - s.y_edges[0])
    return (x - hx, x + hx), (y - hy, y + hy)


def _cell_lines(ax, s: MapSlice, far: float, **style) -> None:
    from matplotlib.collections import LineCollection

    inner_x, inner_y = s.x_edges[1:-1], s.y_edges[1:-1]  # edge cells extend outwards
    lines = [[(e, -far), (e, far)] for e in inner_x] + [[(-far, e), (far, e)] for e in inner_y]
    ax.add_collection(LineCollection(lines, **style))


def _scale_bar(ax, b: BallView, window, label: str) -> None:
    """A bar of one l_inf radius along the x axis, labelled with its length in x's units."""
    from matplotlib.offsetbox import AnchoredOffsetbox, AuxTransformBox, TextArea, VPacker
    from matplotlib.patches import Rectangle

    r = b.radius_inf if np.isfinite(b.radius_inf) and b.radius_inf > 0 else b.radius_2
    if not (np.isfinite(r) and r > 0):
        return
    length = r * b.weights[b.dims[0]]
    height = 0.012 * (window[1][1] - window[1][0])
    bar = AuxTransformBox(ax.transData)
    bar.add_artist(Rectangle((0, 0), length, height, color="black"))
    text = TextArea(f"r = {number(r)}: {number(length)} in {label}", textprops={"fontsize": 7})
    box = VPacker(children=[bar, text], align="center", pad=0, sep=3)
    ax.add_artist(AnchoredOffsetbox("lower left", child=box, pad=0.4, frameon=True, borderpad=0.5))


def _context_inset(ax, b: BallView, s: MapSlice, card: ModelCard, discrete: bool, window):
    """Where the close-up sits among the cells around the state (when it is smaller than one
    cell): an inset two and a half cells wide, the close-up marked on it."""
    from matplotlib.patches import Rectangle

    i, j = b.dims
    x, y = b.state[i], b.state[j]
    gx, gy = s.x_edges[1] - s.x_edges[0], s.y_edges[1] - s.y_edges[0]
    (x0, x1), (y0, y1) = window
    if x1 - x0 >= gx and y1 - y0 >= gy:
        return
    around = ((x - 2.5 * gx, x + 2.5 * gx), (y - 2.5 * gy, y + 2.5 * gy))
    inset = ax.inset_axes((0.69, 0.69, 0.3, 0.3))  # clear of the balls (within 1/6 of centre)
    _draw_actions(inset, s, card, discrete, alpha=0.6, window=around)
    _cell_lines(inset, s, 1e6 * (gx + gy + abs(x) + abs(y)), colors="white", linewidths=0.4)
    inset.set_xlim(*around[0])
    inset.set_ylim(*around[1])
    inset.add_patch(
        Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor="black", linewidth=1.2)
    )
    inset.plot(x, y, marker="X", color="white", markeredgecolor="black", markersize=5)
    inset.set_xticks([])
    inset.set_yticks([])
    inset.set_xlabel("around the state", fontsize=7, labelpad=1)


@_styled
def ball_figure(b: BallView, s: MapSlice, card: ModelCard, *, discrete: bool) -> Figure:
    """A state, its l_inf and l_2 certificate balls, and the witness of each.

    The view spans three radii around the state (:func:`ball_window`), with a scale bar of one
    radius; when that is smaller than a cell, an inset shows the cells around it.
    """
    from matplotlib.patches import Ellipse, Rectangle
    from matplotlib.ticker import MaxNLocator

    fig = _figure()
    ax = _main_axes(fig)
    i, j = b.dims
    x, y = b.state[i], b.state[j]
    wx, wy = b.weights[i], b.weights[j]
    window = ball_window(b, s)
    handles, _ = _draw_actions(ax, s, card, discrete, alpha=0.45, window=window)
    ax.set_xlim(*window[0])
    ax.set_ylim(*window[1])
    for axis in (ax.xaxis, ax.yaxis):  # long tick labels at small radii: few of them
        axis.set_major_locator(MaxNLocator(nbins=4))
    hx, hy = window[0][1] - x, window[1][1] - y
    _cell_lines(ax, s, 1e6 * (hx + hy + abs(x) + abs(y)), colors="white", linewidths=0.5)
    blue, vermilion = OKABE_ITO[4], OKABE_ITO[5]
    if np.isfinite(b.radius_inf):
        ax.add_patch(
            Rectangle(
                (x - b.radius_inf * wx, y - b.radius_inf * wy),
                2 * b.radius_inf * wx,
                2 * b.radius_inf * wy,
                fill=False,
                edgecolor=blue,
                linewidth=1.6,
                label=f"l_inf ball, r = {number(b.radius_inf)}",
            )
        )
    if np.isfinite(b.radius_2):
        ax.add_patch(
            Ellipse(
                (x, y),
                2 * b.radius_2 * wx,
                2 * b.radius_2 * wy,
                fill=False,
                edgecolor=vermilion,
                linewidth=1.6,
                linestyle="--",
                label=f"l_2 ball, r = {number(b.radius_2)}",
            )
        )
    ax.plot(x, y, **CROSS, label="state")
    # The l_2 witness is drawn smaller, on top: where both witnesses are the same point, both
    # stay visible.
    for w, colour, marker, size, name in (
        (b.witness_inf, blue, "s", 10, "l_inf witness"),
        (b.witness_2, vermilion, "o", 5, "l_2 witness"),
    ):
        if w is not None:
            ax.plot([x, w[i]], [y, w[j]], color=colour, linewidth=0.8, linestyle=":")
            ax.plot(
                w[i],
                w[j],
                marker=marker,
                markersize=size,
                color=colour,
                markeredgecolor="black",
                linestyle="none",
                label=name,
            )
    _axis_labels(ax, s, card)
    _scale_bar(ax, b, window, ax.get_xlabel() or f"dimension {i}")
    _context_inset(ax, b, s, card, discrete, window)
    ax.set_title(f"state #{b.index}: certificate balls and witnesses (close-up)")
    shapes, names = ax.get_legend_handles_labels()
    _legend_right(ax, handles=handles + shapes, labels=[h.get_label() for h in handles] + names)
    return fig


@_styled
def certificate_cdf(cert: Certification, norm_label: str) -> Figure:
    """Empirical CDF of the visited states' certificates, with the budgets marked."""
    fig = _figure(6.4, 3.8)
    ax = fig.add_axes((0.1, 0.13, 0.86, 0.77))
    r = np.sort(cert.radii)
    n = len(r)
    finite = r[np.isfinite(r)]
    if len(finite):
        xs = np.concatenate([[0.0], finite])
        ys = np.arange(len(xs)) / n
        ax.step(xs, ys, where="post", color=OKABE_ITO[4], linewidth=1.5, label="visited states")
    for k, c in enumerate(cert.certified):
        ax.axvline(
            c.eps,
            color=OKABE_ITO[(k + 5) % 7],
            linestyle="--",
            linewidth=1.0,
            label=f"eps = {c.eps:g}: {c.fraction:.1%} certified",
        )
    inf = n - len(finite)
    if inf:
        ax.axhline(
            len(finite) / n,
            color="grey",
            linestyle=":",
            linewidth=1.0,
            label=f"{inf / n:.1%} have no differing cell (inf)",
        )
    ax.set_ylim(0, 1.02)
    ax.set_xlim(left=0)
    ax.set_xlabel(f"certificate ({norm_label})")
    ax.set_ylabel("fraction of states with certificate <= x")
    ax.set_title("distribution of certificates over visited states")
    ax.legend(fontsize=8, frameon=False, loc="lower right")
    return fig


def curve_key(row: AttackRow) -> str:
    """The row's label without its budget: rows with the same key form one curve."""
    if row.budget_name is None:
        return row.label
    return " ".join(w for w in row.label.split() if not w.startswith(f"{row.budget_name}="))


def _dodge(k: int, n: int, budgets) -> float:
    """Sideways shift of curve ``k`` of ``n``: 1% of the budget range per curve, centred."""
    span = (max(budgets) - min(budgets)) if len(budgets) else 0.0
    return (k - (n - 1) / 2) * 0.01 * (span or 1.0) if n > 1 else 0.0


@_styled
def returns_curves(att: Attacks) -> Figure:
    """Mean return (± one standard deviation) against the budget, one curve per attack."""
    nominal = [r for r in att.rows if r.budget is None]
    rows = [r for r in att.rows if r.budget is not None]
    budgets = sorted({r.budget_name for r in rows}) or ["eps"]
    fig = _figure(6.4 if len(budgets) == 1 else 9.6, 4.0)
    fig.subplots_adjust(
        left=0.1 if len(budgets) == 1 else 0.075, right=0.98, bottom=0.13, top=0.88, wspace=0.08
    )
    axes = fig.subplots(1, len(budgets), squeeze=False, sharey=True)[0]
    markers = "osD^vP*X"
    styles = ("-", "--", "-.", ":")
    keys = list(dict.fromkeys(curve_key(r) for r in rows))
    for ax, name in zip(axes, budgets):
        for nom in nominal:
            ax.axhline(nom.mean, color="black", linewidth=1.0, label=f"{nom.label}: {nom.mean:.1f}")
            ax.axhspan(nom.mean - nom.std, nom.mean + nom.std, color="black", alpha=0.08)
        for k, key in enumerate(keys):
            pts = sorted(
                (r for r in rows if curve_key(r) == key and r.budget_name == name),
                key=lambda r: r.budget,
            )
            if not pts:
                continue
            # Curves that coincide (PGD and the cell attack both at the floor, say) stay
            # visible: each later curve is thinner, with a smaller marker and its own dash,
            # drawn on top, and shifted sideways by a small share of the budget range.
            xs = np.array([r.budget for r in pts], dtype=float)
            ax.errorbar(
                xs + _dodge(k, len(keys), [r.budget for r in rows if r.budget_name == name]),
                [r.mean for r in pts],
                yerr=[r.std for r in pts],
                color=OKABE_ITO[k % 7],
                marker=markers[k % len(markers)],
                markersize=max(8 - 1.5 * k, 3.5),
                linestyle=styles[k % len(styles)],
                capsize=3,
                linewidth=max(2.4 - 0.4 * k, 1.0),
                zorder=3 + k,
                label=key,
            )
        ax.set_xlabel(name)
        ax.legend(fontsize=8, frameon=False)
    axes[0].set_ylabel("accumulated reward (mean ± std)")
    fig.suptitle(
        "return under attack against the budget (curves shifted slightly sideways to stay visible)",
        fontsize=10,
    )
    return fig


_ID = re.compile(r'\bid="([^"]+)"')


def figure_svg(fig: Figure, prefix: str) -> str:
    """The figure as an inline ``<svg>`` element; element ids are prefixed to stay unique."""
    from matplotlib import rc_context

    buf = io.StringIO()
    with rc_context(_RC):
        fig.savefig(
            buf,
            format="svg",
            metadata={"Date": None, "Creator": None, "Format": None, "Type": None},
        )
    text = buf.getvalue()
    text = text[text.index("<svg") :]
    ids = set(_ID.findall(text))
    for old in sorted(ids, key=len, reverse=True):
        new = f"{prefix}-{old}"
        text = text.replace(f'id="{old}"', f'id="{new}"').replace(f"#{old})", f"#{new})")
        text = text.replace(f'href="#{old}"', f'href="#{new}"')
    return text
