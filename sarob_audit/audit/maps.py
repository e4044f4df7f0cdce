"""The data behind the report's maps (the paper's Fig. 1): actions, regions and certificates.

Everything comes from the swept action table and the certify module:
:func:`~sarob_audit.certify.maps.certificate_map` gives the certificate of every cell centre,
:func:`~sarob_audit.certify.maps.action_regions` the connected same-action regions, and
:func:`~sarob_audit.certify.certify` the l_inf and l_2 certificates of the state drawn with its
balls. A 2-D grid gets one map. A grid with more dimensions gets 2-D slices through chosen
visited states (those with the smallest certificates), for one pair of dimensions: the pair
given with ``--dims``, or else the pair along which those states' witnesses move farthest
(weighted by the norm weights), where the smallest certificates are decided.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from sarob_audit.audit.labels import state_labels
from sarob_audit.audit.results import BallView, FixedDim, Maps, MapSlice, Note, Region
from sarob_audit.certify.certificate import certify
from sarob_audit.certify.document import CertifiedState, CertifyRecord
from sarob_audit.certify.maps import action_regions, certificate_map
from sarob_audit.certify.sweep import ActionTable
from sarob_audit.core.policy import AbstractPolicy, is_plain, require_grid
from sarob_audit.core.threat import Norm, ThreatModel
from sarob_audit.errors import ConfigError

#: Grids up to this many cells get a whole-grid certificate map; larger ones certify slice cells.
WHOLE_MAP_CELLS = 5_000_000

#: Most cells per slice whose centres are certified one by one (continuous or very large grids).
SLICE_CERTIFY_CELLS = 20_000

#: Regions listed in the report.
TOP_REGIONS = 10


def choose_dims(rec: CertifyRecord, n: int, weights: np.ndarray) -> tuple[tuple[int, int], str]:
    """The pair of dimensions to draw and why (grids with more than two dimensions)."""
    rows = rec.chosen
    if not rows:
        return (
            0,
            1,
        ), "no visited state has a finite certificate, so the first two dimensions are shown"
    move = np.zeros(n)
    for r in rows:
        move += np.abs(np.array(r.witness) - np.array(r.state)) / weights
    order = np.argsort(-move, kind="stable")
    i, j = sorted(int(d) for d in order[:2])
    return (i, j), (
        f"dimensions {i} and {j} are where the witnesses of the {len(rows)} smallest-certificate "
        "states move farthest (weighted), so the smallest certificates are decided in this plane"
    )


def check_dims(policy: AbstractPolicy, dims: tuple[int, int]) -> tuple[int, int]:
    """``--dims`` checked against the policy's grid (a plain policy has none)."""
    if is_plain(policy):
        require_grid(policy, "--dims (maps of grid cells)")
    n = policy.grid.n
    i, j = dims
    if n >= 2 and (i == j or not (0 <= i < n and 0 <= j < n)):
        raise ConfigError(f"--dims {i},{j}: need two different dimensions between 0 and {n - 1}")
    return (int(i), int(j)) if n >= 2 else dims


def _plane(values: np.ndarray, cell: np.ndarray, dims: tuple[int, int]) -> np.ndarray:
    """The 2-D plane of an n-D array through ``cell`` along ``dims``, shaped ``(K_x, K_y)``."""
    i, j = dims
    index = [int(c) for c in cell]
    index[i], index[j] = slice(None), slice(None)
    plane = values[tuple(index)]
    return plane.T if i > j else plane


def _plane_cells(grid, cell: np.ndarray, dims: tuple[int, int]) -> np.ndarray:
    """``(K_x * K_y, n)`` indices of the plane's cells, in ``(K_x, K_y)`` C order."""
    i, j = dims
    kx, ky = grid.shape[i], grid.shape[j]
    cells = np.tile(np.asarray(cell, dtype=np.int64), (kx * ky, 1))
    cells[:, i] = np.repeat(np.arange(kx), ky)
    cells[:, j] = np.tile(np.arange(ky), kx)
    return cells


def _slice_certificates(policy, table, cell, dims, threat: ThreatModel) -> np.ndarray | None:
    grid = policy.grid
    cells = _plane_cells(grid, cell, dims)
    if len(cells) > SLICE_CERTIFY_CELLS:
        return None
    certs = certify(policy, grid.cell_centre(cells), threat, table=table)
    return certs.radius.reshape(grid.shape[dims[0]], grid.shape[dims[1]])


def _ball(policy, table, row: CertifiedState, dims, threat: ThreatModel) -> BallView:
    state = np.array(row.state)[None, :]
    inf = certify(policy, state, replace(threat, norm=Norm.INF), table=table)
    l2 = certify(policy, state, replace(threat, norm=Norm.L2), table=table)

    def witness(c):
        return tuple(float(v) for v in c.witness[0]) if c.has_witness[0] else None

    return BallView(
        index=row.index,
        dims=dims,
        state=row.state,
        action=row.action,
        weights=threat.weights,
        radius_inf=float(inf.radius[0]),
        witness_inf=witness(inf),
        radius_2=float(l2.radius[0]),
        witness_2=witness(l2),
    )


def _why_not_drawn(policy: AbstractPolicy, table: ActionTable | None) -> Note | None:
    """Why no map can be drawn, or None when one can."""
    if is_plain(policy):
        return Note(
            "info",
            "Maps were not drawn: they show grid cells, and this policy has no abstraction "
            "layer (a plain policy).",
        )
    grid = policy.grid
    if grid.n < 2:
        return Note("info", "Maps were not drawn: they need a grid with at least two dimensions.")
    if table is None:
        return Note(
            "info",
            "Maps were not drawn: they need the swept action table, and certificates were "
            f"searched locally per state instead (the local strategy; the grid has "
            f"{grid.n_cells:.3g} cells).",
        )
    return None


def _dims(rec: CertifyRecord, n: int, dims: tuple[int, int] | None) -> tuple[tuple[int, int], str]:
    """The pair of dimensions to draw, and why."""
    if dims is not None:
        return dims, f"dimensions {dims[0]} and {dims[1]} were chosen with --dims"
    if n == 2:
        return (0, 1), "the grid is two-dimensional, so the map shows all of it"
    return choose_dims(rec, n, rec.threat.w)


def _planes(rec: CertifyRecord, grid, dims, slices: int) -> tuple[list, list[Note]]:
    """``(cell, through)`` of each plane to draw: through the chosen states, one per slice."""
    chosen = rec.chosen
    through_rows = chosen[: max(1, slices)] if grid.n > 2 else chosen[:1]
    planes: list[tuple[np.ndarray, int | None]] = []
    seen: set[tuple[int, ...]] = set()
    for r in through_rows:
        cell = np.array(r.cell, dtype=np.int64)
        key = tuple(np.delete(cell, list(dims)))
        if key not in seen:
            seen.add(key)
            planes.append((cell, r.index))
    if planes:
        return planes, []
    notes = []
    if grid.n > 2:
        notes.append(
            Note(
                "info",
                "The map slice passes through the grid's middle cell: "
                "no state has a finite certificate.",
            )
        )
    return [(np.array(grid.shape) // 2, None)], notes


def _fixed(grid, cell, dims, labels) -> tuple[FixedDim, ...]:
    """The dimensions a slice holds fixed, each at its cell."""
    return tuple(
        FixedDim(
            d,
            labels[d],
            int(cell[d]),
            float(grid.edges[d][cell[d]]),
            float(grid.edges[d][cell[d] + 1]),
        )
        for d in range(grid.n)
        if d not in dims
    )


def build_maps(
    policy: AbstractPolicy,
    table: ActionTable | None,
    rec: CertifyRecord,
    *,
    dims: tuple[int, int] | None = None,
    slices: int = 3,
) -> tuple[Maps | None, list[Note]]:
    """The maps section for certificates ``rec``, and notes about what was left out."""
    if dims is not None:
        dims = check_dims(policy, dims)
    missing = _why_not_drawn(policy, table)
    if missing is not None:
        return None, [missing]
    grid = policy.grid
    threat = rec.threat
    dims, reason = _dims(rec, grid.n, dims)
    discrete = policy.action.is_discrete
    whole = certificate_map(table, threat) if discrete and grid.n_cells <= WHOLE_MAP_CELLS else None
    regions = action_regions(table) if discrete else None
    actions = table.actions if discrete else table.actions[..., 0]
    planes, notes = _planes(rec, grid, dims, slices)
    labels = state_labels(policy.env_id, grid.n) or tuple(f"s{k}" for k in range(grid.n))
    out = []
    for cell, through in planes:
        certs = (
            _plane(whole, cell, dims)
            if whole is not None
            else _slice_certificates(policy, table, cell, dims, threat)
        )
        if certs is None:
            notes.append(
                Note(
                    "info",
                    "The certificate heatmap was left out: a slice has more than "
                    f"{SLICE_CERTIFY_CELLS:,} cells.",
                )
            )
        out.append(
            MapSlice(
                dims=dims,
                x_edges=tuple(float(v) for v in grid.edges[dims[0]]),
                y_edges=tuple(float(v) for v in grid.edges[dims[1]]),
                fixed=_fixed(grid, cell, dims, labels),
                through=through,
                actions=np.asarray(_plane(actions, cell, dims)),
                regions=None if regions is None else np.asarray(_plane(regions.labels, cell, dims)),
                certificates=certs,
            )
        )
    if not discrete:
        notes.append(
            Note(
                "info",
                "Same-action regions are drawn for discrete actions only; "
                "the action map shows the first action component.",
            )
        )
    chosen = rec.chosen
    maps = Maps(
        slices=tuple(out),
        dims_reason=reason,
        region_count=0 if regions is None else regions.count,
        regions=tuple(Region(r, a, s) for r, a, s in regions.largest(TOP_REGIONS))
        if regions
        else (),
        ball=_ball(policy, table, chosen[0], dims, threat) if chosen else None,
    )
    return maps, notes
